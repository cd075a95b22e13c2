<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tentacle_bringup</name>
  <version>0.1.0</version>
  <description>TentaMorph node graphs (sim, rig, emulated): one Python description per graph, its
    parameter file, launch files built from that description, and a runner that starts a graph
    without launch (wheel-only set-ups), in order, each node up before the next.</description>
  <maintainer email="maintainers@users.noreply.tentamorphros.example">TentaMorph-ROS maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- the packages whose nodes the graphs start -->
  <exec_depend>tentacle_model</exec_depend>
  <exec_depend>tentacle_ros</exec_depend>
  <exec_depend>tentacle_driver</exec_depend>
  <exec_depend>tentacle_vision</exec_depend>
  <exec_depend>tentacle_sim</exec_depend>
  <exec_depend>tentacle_policy</exec_depend>
  <!-- the experiment command (tentacle_bringup.experiment): StartEpisode, Episode -->
  <exec_depend>tentacle_interfaces</exec_depend>
  <!-- tentacle-rig (Trigger services, the estop topic) and tentacle-diag (/diagnostics) -->
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <!-- the runner: its own node watches the graph; the description and parameter files -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- launch/*.launch.py, on a full ROS 2 install (not published as wheels) -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>rcl_interfaces</test_depend>  <!-- test_param_descriptors reads the descriptors -->
  <test_depend>python3-opencv</test_depend>  <!-- test_docs renders a board through tentacle_sim -->
  <test_depend>python3-pytest</test_depend>
  <!-- the tests talk to the graphs they start -->
  <test_depend>sensor_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
