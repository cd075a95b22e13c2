<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tentacle_interfaces</name>
  <version>0.1.0</version>
  <description>Messages and services of the TentaMorph rig: TendonDesign (the hardware
    parameters), Episode (reaching episode start/end) and SetDesign (online design swap).</description>
  <maintainer email="maintainers@users.noreply.tentamorphros.example">TentaMorph-ROS maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <!-- installs tentacle_interfaces/contract.py next to the generated Python messages -->
  <buildtool_depend>ament_cmake_python</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>builtin_interfaces</depend>
  <depend>geometry_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>
  <!-- contract.qos_profile builds rclpy QoS profiles (imported when called) -->
  <exec_depend>rclpy</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
