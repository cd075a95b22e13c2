# E3, goal reaching via a multi-goal policy (paper Sec. IV-A): one shared design (all
# parameters free) and one policy for goals sampled uniformly in a disk of radius 50 mm
# around the paper's (-0.16, 0) = base frame (0, -0.16); the goal joins the observation.
# Evaluation: 20 goals drawn by the task's sampler (metrics "evaluation"), and, on goals
# training never saw, the paper's protocol (20 goals x 10 executions, each execution sensed
# as the rig senses, so repeats differ) and 1,000 fresh goals uniform in the disk, each beside
# the floor its design allows (the closest the exact model of the design gets over the whole
# winch range; metrics "disk_evaluation", summary.md).
#
# The design decides E3: with the PPO design gradient alone the floor over the disk was a
# median 20.6 mm (the policy ended 22.0 mm off: it lost little; the design could not reach).
# So the static search asks one design to reach 25 points of the disk (its centre, 8 at half
# the radius, 16 on the rim; 1,024 random designs, 600 iterations), the design is refined over 64
# goals after training, and the policy and the design are then refined together by exact
# gradients over 256 goals on their mean final distance (stages.policy_refine_*).
# Run: tentacle-codesign train --config config/codesign/e3.yaml --run-dir runs/e3
method: direct
design: config/designs/paper_initial.yaml
free: [flexion_radii, pre_elongation, link_lengths]
seed: 0
budget_steps: 1000000
num_envs: 512
checkpoint_every: 10
eval_episodes: 20
fresh_eval_goals: 1000
task:
  paper_goal_center: [-0.16, 0.0]   # -> base frame (0.0, -0.16)
  goal_radius: 0.05
  horizon: 30
  action_mode: increment
  max_step: 0.5
  bonus: 0.01
  bonus_radius: 0.002
direct:
  design_lr: 0.01           # from the searched design; 0.2 (without the search) moved it off the disk:
                            # its floor went from a median of 0.0 to 15.6 mm over 1 M steps
  batch: 64                # random goals: average the design gradient over 64 of them
  start_inset: 0.02
stages:
  warm_start: 1024          # 256 left seed 4 a design 38.8 mm from its worst disk point (1024: 22.8 mm)
  warm_start_iters: 600
  refine_steps: 200
  refine_lr: 0.01
  refine_batch: 64
  policy_refine_steps: 400
  policy_refine_batch: 256
  policy_refine_lr: 0.001
  policy_refine_design_lr: 0.01
  policy_refine_loss: distance   # the mean final distance, not its square: with the square, the goals
                                 # the design cannot reach drowned the rest (seeds 1 and 4 stalled at an
                                 # rms of 6.5 and 6.0 mm; from seed 1's state, the mean moved 4.8 -> 2.5 mm)
