# E1 with MORPH as the paper runs it: config/codesign/e1.yaml's goals, budget, seed and MORPH
# settings (read its comments), without the exact-model stages our E1 adds around training
# (no static search before it, no design refinement after it). This is the column to compare
# with the paper's MORPH; e1.yaml's MORPH column is MORPH plus those stages.
#
# Run: tentacle-codesign experiment e1 --config config/codesign/e1_morph_paper.yaml --run-dir runs/e1_morph_paper --jobs 2
experiment: e1
method: morph
baselines: []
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
morph: {alpha: 10.0, extract_every: 2}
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
