<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tentacle_policy</name>
  <version>0.1.0</version>
  <description>TentaMorph policy side. For now the recorder: the topic contract's topics to MCAP
    files laid out as rosbag2 writes them (ros2 profile, ros2msg schemas, cdr, zstd chunks).</description>
  <maintainer email="maintainers@users.noreply.tentamorphros.example">TentaMorph-ROS maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>tentacle_model</exec_depend>
  <exec_depend>tentacle_ros</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- the policy node runs the trained policy (policy.pt) -->
  <exec_depend>python3-torch</exec_depend>
  <!-- no rosdep key: pip packages (requirements.txt) -->
  <!-- pip: mcap (writes the recorder's MCAP files) -->
  <!-- pip: rosbags (the replay analysis reads bags) -->
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>tentacle_interfaces</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- test_identify drives the emulated rig -->
  <test_depend>tentacle_sim</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
