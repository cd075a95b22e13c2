<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tentacle_model</name>
  <version>0.1.0</version>
  <description>Exact energy model of the TentaMorph underactuated tendon-driven planar chain:
    design validation, equilibrium solver (numpy/torch) and kinematics.</description>
  <maintainer email="maintainers@users.noreply.tentamorphros.example">TentaMorph-ROS maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- the ROS side (sim_node, tentacle_model.ros: node main, topic owner, conversions, TF);
       the pure model imports none of these -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>tentacle_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- the torch back end of the solver (optional at run time: torch is imported only for tensors) -->
  <test_depend>python3-torch</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
