<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tentacle_driver</name>
  <version>0.1.0</version>
  <description>Driver for the rig's Dynamixel XM430 winch servos over Protocol 2.0 (dynamixel-sdk),
    with safety rules and diagnostics (its emulated bus for dry runs and tests is tentacle_sim's).</description>
  <maintainer email="maintainers@users.noreply.tentamorphros.example">TentaMorph-ROS maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>tentacle_model</exec_depend>
  <exec_depend>tentacle_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <!-- the ROS package of ROBOTIS' SDK (from PyPI as dynamixel-sdk in a wheel-only install) -->
  <exec_depend>dynamixel_sdk</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <!-- the driver is a lifecycle node -->
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>tentacle_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- test stand-ins: tentacle_sim (the tests drive this package against the stand-ins, which
       exec-depend on it: a test_depend would be a cycle) -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
