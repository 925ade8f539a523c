<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>eha_amplifier</name>
  <version>0.1.0</version>
  <description>Driver of the Infranor SMT-BD1 servo amplifier over RS232 (volts to CV speed commands) and its emulator.</description>
  <maintainer email="eha@example.org">eha developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>eha_msgs</exec_depend>
  <exec_depend>eha_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>python3-serial</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
