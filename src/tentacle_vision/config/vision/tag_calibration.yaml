# tentacle-vision-calibrate tags: table plane, base frame, joint offsets (rad) and link frames
# (m, m, rad) measured from one capture of the straight chain. Regenerate, do not edit.
camera_from_plane:
  rotation:
  - [3.377862512890453e-06, 0.9999998374428521, -0.0005701779195336578]
  - [0.9999999089482264, -3.6211694279023623e-06, -0.00042672054839549043]
  - [-0.00042672254373986583, -0.000570176426214603, -0.9999997464033247]
  translation: [-2.567551601480855e-05, -0.16986970811834526, 0.5995967779175452]
base_in_base_tag: [0.035, -0.0, 0.0005574330695140072]
joint_offsets: [0.0002459484624237618, -0.0003945636290629828, -1.6625629818634025e-05]
link_in_tag:
- [-0.05995006431412592, -4.505790033955209e-06, -0.0002459484624238483]
- [-0.05986051560043337, -2.8276952127569446e-05, 0.00014861516663899297]
- [-0.05975454723149176, -2.9124299265772158e-05, 0.00016524079645754627]
end_effector_in_tag: [0.06024545113023699, -9.29540378110302e-06]
meta:
  source: emulated
  note: >-
    Measured on the rendered camera of the emulated rig (shipped camera_info.yaml), not on a real
    rig: joint_estimator refuses it for source device or topic unless allow_emulated_calibration
    is true. Calibrate a real rig with tentacle-vision-calibrate capture and tags (they write
    $TENTAMORPH_HOME/vision/tag_calibration.yaml).
  reprojection_rms_px: 0.015334887958375986
  straightness_m: 8.690562269711066e-08
  tag_ids: [0, 1, 2, 3]
  tag_size: 0.03
  images: [/tmp/straight7.png]
  camera: config/vision/camera_info.yaml
  tags: config/vision/tags.yaml
  design: config/designs/paper_initial.yaml
