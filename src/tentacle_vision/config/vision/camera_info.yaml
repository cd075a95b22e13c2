# Intrinsics of the overhead camera (ROS camera_info YAML, px). These are the emulated rig's
# camera (tentacle_sim.renderer.default_camera: 640x480, fx = fy = 600 px, no distortion).
# meta.source: emulated (below): a real camera must be calibrated (tentacle-vision-calibrate).
image_width: 640
image_height: 480
camera_name: overhead
camera_matrix:
  rows: 3
  cols: 3
  data: [600.0, 0.0, 319.5, 0.0, 600.0, 239.5, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.0, 0.0, 0.0, 0.0, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [600.0, 0.0, 319.5, 0.0, 0.0, 600.0, 239.5, 0.0, 0.0, 0.0, 1.0, 0.0]
meta:
  source: emulated
  note: >-
    The rendered camera's intrinsics (tentacle_sim.renderer.default_camera), not a real camera's:
    joint_estimator refuses this file for source device or topic unless
    allow_emulated_calibration is true. Calibrate a real camera with tentacle-vision-calibrate
    capture and intrinsics (they write $TENTAMORPH_HOME/vision/camera_info.yaml).
