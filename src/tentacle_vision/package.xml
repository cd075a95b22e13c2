<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tentacle_vision</name>
  <version>0.1.0</version>
  <description>Overhead-camera joint estimator of the TentaMorph chain: AprilTag/ArUco detection
    to joint_states and end_effector, camera and tag calibration (the rendered camera of the
    tests and the emulated rig is tentacle_sim's).</description>
  <maintainer email="maintainers@users.noreply.tentamorphros.example">TentaMorph-ROS maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>tentacle_model</exec_depend>
  <exec_depend>tentacle_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- cv2.aruco.ArucoDetector: OpenCV >= 4.7 (pip opencv-python-headless where the distro's is older) -->
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>tentacle_interfaces</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- test stand-ins: tentacle_sim (the tests drive this package against the stand-ins, which
       exec-depend on it: a test_depend would be a cycle) -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
