<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>eha_sim</name>
  <version>0.1.0</version>
  <description>Simulator of the EHA: the nonlinear plant and linear model, batch runner, the thesis's campaigns and report, bags, and the nodes of the simulated graph.</description>
  <maintainer email="eha@example.org">eha developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>eha_msgs</exec_depend>
  <exec_depend>eha_amplifier</exec_depend>
  <exec_depend>eha_common</exec_depend>
  <exec_depend>eha_encoder</exec_depend>
  <exec_depend>eha_controller</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
