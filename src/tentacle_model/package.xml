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
  <!-- paths.py reads the ament index (lazily) to find shipped files; the model imports no
       rclpy and no message package (the nodes live in tentacle_sim and tentacle_ros) -->
  <exec_depend>ament_index_python</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- the torch back end of the solver (optional at run time: torch is imported only for tensors) -->
  <test_depend>python3-torch</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
