<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tentacle_ros</name>
  <version>0.1.0</version>
  <description>The ROS kit every TentaMorph node shares: the one main() of a node, parameters
    declared and checked in one call, model/message conversions, the chain's TF and
    robot_description, and the owner check of a topic.</description>
  <maintainer email="maintainers@users.noreply.tentamorphros.example">TentaMorph-ROS maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>tentacle_model</exec_depend>
  <exec_depend>tentacle_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
