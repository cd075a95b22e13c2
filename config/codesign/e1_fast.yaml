# E1 trained fast (issue 11, item 4): config/codesign/e1.yaml (read its comments) with the
# training loop's throughput raised about 5x on 2 cores, in about the same wall time as
# e1.yaml's 600 k steps:
#   - 4,096 environments instead of 512: the exact solver's cost per step is mostly Python
#     and dispatch overhead at 512 (3.6 ms a batch step), so 8x the environments cost about
#     2x the time (bench/bench_env.py);
#   - 2 torch threads (the PPO update's matrix products split; the solver does not gain);
#   - 8 minibatches (15,360 samples) x 3 epochs per update instead of 16 x 5 (960 samples):
#     fewer, larger gradient steps, each sample reused 3 times, at a learning rate of 3e-3
#     instead of 1e-3 (the larger minibatches' gradients are less noisy; at 1e-3 PPO alone
#     ended 22-29 mm off on goals 1 and 6, at 3e-3 0.3-2 mm);
#   - MORPH's hardware constraint reuses the proxy pass of the policy's log-probability
#     (morph.reuse_outcome) instead of a second pass on the same inputs;
#   - 5 M steps instead of 0.6 M (40 updates instead of 39).
# bench/bench_training.py trains both configs side by side and prints the throughput ratio
# and the final distance each reaches.
#
# Run: tentacle-codesign experiment e1 --config config/codesign/e1_fast.yaml --run-dir runs/e1_fast --jobs 1
experiment: e1
method: direct
baselines: [morph, cmaes, fixed]
design: config/designs/paper_initial.yaml
free: [flexion_radii, pre_elongation, link_lengths]
seed: 0
num_envs: 4096
budget_steps: 5000000   # 40 updates of 4,096 x 30 steps
threads: 2
ppo: {num_minibatches: 8, update_epochs: 3, learning_rate: 0.003}
task:
  horizon: 30
  action_mode: increment
  max_step: 0.5
  bonus: 0.01
  bonus_radius: 0.002
direct: {design_lr: 0.05, batch: 1, start_inset: 0.02}
morph: {alpha: 10.0, extract_every: 2, reuse_outcome: true}
stages: {warm_start: 128, warm_start_iters: 300, refine_steps: 200, refine_lr: 0.01}
# baseline (c) with e1.yaml's budget (600 k steps): 4 generations x 6 candidates x 25 k steps, each
# candidate a fixed-design policy from scratch (128 environments: 6 PPO updates)
cmaes: {popsize: 6, generations: 4, sigma: 0.2, candidate_steps: 25000}
by_method:
  morph:
    ppo: {target_kl: 0.05}
  cmaes:   # as in e1.yaml
    num_envs: 128
    threads: 1
    ppo: {num_minibatches: 16, update_epochs: 5, learning_rate: 0.001}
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
