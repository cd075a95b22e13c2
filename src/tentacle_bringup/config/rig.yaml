# Parameters of the `rig` graph (tentacle_bringup.graphs): driver_node + joint_estimator (own
# camera) + recorder + policy_node, namespace /tentacle. A ROS 2 --params-file: /** applies to
# every node of the graph (a node that does not declare a parameter ignores it), /tentacle/<node>
# to one node; later sections win. Relative paths are relative to the working directory: start
# the graph from the repository root.
/**:
  ros__parameters:
    design_file: config/designs/e2_stage1_direct.yaml   # the E2 stage-1 chain as built
/tentacle/driver_node:
  ros__parameters:
    config: config/driver/xm430_rig.yaml   # port, baud rate, servo IDs, zero offsets, safety
/tentacle/joint_estimator:
  ros__parameters:
    source: device             # the overhead camera (V4L2)
    device: '0'                # better its /dev/v4l/by-id/... path: an index may open a laptop webcam
    width: 640                 # px, asked of the camera; must be camera_info's size
    height: 480
    pixel_format: MJPG         # V4L2 FourCC ('' = the camera's own)
    fps: 30.0                  # Hz asked of the camera
    # this rig's calibrations (tentacle-vision-calibrate writes them there), never the shipped
    # emulated ones; a missing one stops the estimator naming the command that makes it
    camera_info_file: $TENTAMORPH_HOME/vision/camera_info.yaml
    calibration_file: $TENTAMORPH_HOME/vision/tag_calibration.yaml
/tentacle/recorder:
  ros__parameters:
    output_dir: bags
/tentacle/policy_node:
  ros__parameters:
    policy: e2_stage1_rig
    mode: closed
    allow_design_mismatch: false
