# E2 for the rig: config/codesign/e2.yaml (read its comments: goals, free fields per stage,
# budgets, seed), trained as config/codesign/e1_rig.yaml trains for the rig: every episode on
# its own build sensed as the rig senses, a static search that asks each stage's design to
# reach its goal on 8 builds too, the design refined over 64 builds, then the policy refined
# by exact gradients over 256 builds with the rig's sensing.
# Run: tentacle-codesign experiment e2 --config config/codesign/e2_rig.yaml --run-dir runs/e2_rig [--method morph]
experiment: e2
method: direct            # direct or morph (override: --method); see the README for the choice
design: config/designs/paper_initial.yaml
seed: 0
num_envs: 512
checkpoint_every: 10
task:
  horizon: 30
  action_mode: increment
  max_step: 0.5           # rad per step (0.3 left stage 2's policy 28-40 mm off in 600k steps)
  bonus: 0.01             # m^2 units, like the reward
  bonus_radius: 0.002
  radius_error: 0.0001
  length_error: 0.0001
  pre_elongation_error: 0.0002
  joint_noise: 0.001
  tip_noise: 0.0002
  winch_noise: 0.0005
  servo_error: 0.01
  obs_lag: 0.1
direct:
  design_lr: 0.05
  ppo_updates: 1
  batch: 1                # fixed goal, fixed start: one rollout is the whole expectation
  start_inset: 0.02       # start 2 % of the range inside a bound (l_pre = 0.6 mm, not 0): see DirectConfig
morph:
  alpha: 10.0             # weight of the hardware constraint
  extract_every: 2        # PPO updates between CMA-ES extractions
stages: {warm_start: 128, warm_start_iters: 300, warm_start_builds: 8, refine_steps: 200, refine_lr: 0.01,
         refine_batch: 64, policy_refine_steps: 300, policy_refine_batch: 256, policy_refine_lr: 0.001}
by_method:                # merged into the runs of one method only
  morph:
    ppo: {target_kl: 0.05}
stage1:
  paper_goal: [0.13, 0.3] # paper (a, b) -> base frame (b, a) = (0.3, 0.13)
  free: [flexion_radii, link_lengths]
  budget_steps: 600000
stage2:
  paper_goal: [0.16, -0.08]   # base frame (-0.08, 0.16)
  free: [pre_elongation]
  budget_steps: 1500000   # the harder reach (the chain curls back past the base): more steps
paper_result_mm: {stage1: 1.8, stage2: 3.2}
notes: >-
  Stage 1 frees the pulley radii and the link lengths (both need re-fabrication; see the
  comment at the top of config/codesign/e2.yaml); stage 2 only the pre-elongations.
