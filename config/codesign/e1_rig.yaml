# E1 for the rig: the policies that are exported to run on a real build (issue 11).
# Same goals, methods, budget and seed as config/codesign/e1.yaml (read its comments); three
# things make the policy correct what it observes instead of replaying one exact design:
#
# 1. every training episode plays on its own build (R^F and L off by up to ±0.1 mm, l_pre by
#    up to ±0.2 mm, uniform, hidden from the observation) sensed as the rig senses it
#    (tentacle_codesign.robust.RIG_SENSING: the camera's joint and tip noise and lag from
#    bench/bench_vision.py, the XM430 encoder, a servo that ends within ±0.01 rad of its
#    command), one equilibrium per step as the policy node's settle rule steps;
# 2. the static search asks for a design that reaches the goal on 8 builds of it too, each
#    with its own winch command (a design that reaches a goal only on a fold of its
#    workspace, a slack tendon or a winch at its limit, loses it on most builds: its floor);
# 3. after the design refinement (over 64 builds), the policy is refined by exact gradients
#    over 256 builds with the rig's sensing (stages.policy_refine_*).
#
# Run: tentacle-codesign experiment e1 --config config/codesign/e1_rig.yaml --run-dir runs/e1_rig --jobs 2
experiment: e1
method: direct
baselines: [morph]
design: config/designs/paper_initial.yaml
free: [flexion_radii, pre_elongation, link_lengths]
seed: 0
num_envs: 512
budget_steps: 600000
task:
  horizon: 30
  action_mode: increment
  max_step: 0.5
  bonus: 0.01
  bonus_radius: 0.002
  radius_error: 0.0001
  length_error: 0.0001
  pre_elongation_error: 0.0002
  joint_noise: 0.001      # rad, std
  tip_noise: 0.0002       # m, std per axis
  winch_noise: 0.0005     # rad, std
  servo_error: 0.01       # rad, uniform ±
  obs_lag: 0.1            # fraction of the step's motion the camera frame may miss
direct: {design_lr: 0.05, batch: 1, start_inset: 0.02}
morph: {alpha: 10.0, extract_every: 2}
stages: {warm_start: 128, warm_start_iters: 300, warm_start_builds: 8, refine_steps: 200, refine_lr: 0.01,
         refine_batch: 64, policy_refine_steps: 300, policy_refine_batch: 256, policy_refine_lr: 0.001}
by_method:
  morph:
    ppo: {target_kl: 0.05}
paper_goals:
  - [0.13, 0.30]
  - [0.16, -0.08]
  - [-0.16, 0.00]
  - [0.00, 0.30]
  - [0.25, 0.15]
  - [0.22, 0.00]
  - [-0.10, 0.28]
  - [-0.22, 0.12]
  - [0.08, 0.20]
paper_result_mm: 1.80   # the paper's mean final error over its nine goals (simulation)
