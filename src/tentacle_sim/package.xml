<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tentacle_sim</name>
  <version>0.1.0</version>
  <description>Every hardware stand-in of the TentaMorph rig, none of which runs on the rig:
    the simulated tentacle (sim_node, the exact model in place of servos and camera), the
    byte-exact Protocol 2.0 servo-bus emulator on a pseudo-terminal with its physical chain
    (build errors, friction, stretch, backlash), and the rendered camera (render_publisher).</description>
  <maintainer email="maintainers@users.noreply.tentamorphros.example">TentaMorph-ROS maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>tentacle_model</exec_depend>
  <exec_depend>tentacle_ros</exec_depend>
  <!-- the XM430 control table and the driver's config, the camera model and tag layout:
       the stand-ins implement the product's hardware as the product sees it -->
  <exec_depend>tentacle_driver</exec_depend>
  <exec_depend>tentacle_vision</exec_depend>
  <exec_depend>tentacle_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>dynamixel_sdk</test_depend>
  <test_depend>tf2_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
