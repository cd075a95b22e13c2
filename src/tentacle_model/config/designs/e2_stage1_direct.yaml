meta:
  name: e2_stage1_direct
  source_run: runs/e2/stage1
  method: direct
  goal_base_frame_m: [0.3, 0.13]
  goal_region_base_frame_m: null
  final_distance_true_model_mm: 2.3946685594588644
  seed: 0
  policy: config/policies/e2_stage1_direct/policy.pt
flexion_radii:
- [0.005, 0.005, 0.005]
- [0.0052950016606531074, 0.008953540467011578, 0.01699344045705571]
winch_radii: [0.01, 0.01]
extension_radius: 0.015
pre_elongation: [0.0, 0.0, 0.0]
link_lengths: [0.11081945410779696, 0.1116890635635295, 0.11323401378612562]
stiffness: 300.0
joint_limits:
- [-1.5707963267948966, 1.5707963267948966]
- [-1.5707963267948966, 1.5707963267948966]
- [-1.5707963267948966, 1.5707963267948966]
winch_limits:
- [-6.283185307179586, 6.283185307179586]
- [-6.283185307179586, 6.283185307179586]
