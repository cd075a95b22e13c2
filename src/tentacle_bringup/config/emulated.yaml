# Parameters of the `emulated` graph (tentacle_bringup.graphs): bus_emulator (pty) +
# driver_node + render_publisher (camera view of true_joint_states) + joint_estimator (topic
# source) + recorder + policy_node, namespace /tentacle. A ROS 2 --params-file: /** applies to
# every node of the graph (a node that does not declare a parameter ignores it),
# /tentacle/<node> to one node; later sections win. Set by the runner / launch file, not here:
# bus_emulator.link (a pty link in the run's temporary directory), driver_node.port (= that
# link) and driver_node.config (= bus_emulator.config). Relative paths are relative to the
# working directory: start the graph from the repository root.
/**:
  ros__parameters:
    design_file: config/designs/e2_stage1_direct.yaml   # the design the rig is told it has
/tentacle/bus_emulator:
  ros__parameters:
    config: config/driver/xm430_rig.yaml   # the servos it emulates (the driver uses the same file)
    physical_chain: ''         # '' = the ideal chain of design_file; else a physical-chain YAML
/tentacle/driver_node:
  ros__parameters:
    require_homing: false      # the emulated servos sit at the config's zero offsets: nothing to home
/tentacle/render_publisher:
  ros__parameters:
    max_rate: 30.0             # Hz, camera frame rate
/tentacle/joint_estimator:
  ros__parameters:
    source: topic              # image_raw + camera_info from render_publisher
    allow_emulated_calibration: true   # the frames are rendered: the shipped (emulated) calibration fits
/tentacle/recorder:
  ros__parameters:
    output_dir: bags
/tentacle/policy_node:
  ros__parameters:
    policy: e2_stage1_rig
    mode: closed
    allow_design_mismatch: false
