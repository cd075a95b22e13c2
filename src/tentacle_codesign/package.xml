<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tentacle_codesign</name>
  <version>0.1.0</version>
  <description>Co-design of the TentaMorph tendon transmission and its reaching policy:
    vectorised torch reaching environment on the exact model, PPO, direct gradient
    co-design and the tentacle-codesign command line. No ROS imports.</description>
  <maintainer email="maintainers@users.noreply.tentamorphros.example">TentaMorph-ROS maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>tentacle_model</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <!-- no rosdep key: pip packages (requirements.txt) -->
  <!-- pip: gymnasium (the Gymnasium wrapper of the reaching environment) -->
  <!-- pip: cma (CMA-ES, the black-box co-design baseline) -->
  <!-- pip: ray (co-design sweeps on a Ray cluster) -->

  <test_depend>tentacle_policy</test_depend>  <!-- test_finetune loads the export with the policy node's loader -->
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
