<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>eha_common</name>
  <version>0.1.0</version>
  <description>Node support every EHA node uses: process runtime, polled subscriptions, real-time helpers, topic names and QoS, node-test fixtures.</description>
  <maintainer email="eha@example.org">eha developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>

  <exec_depend>python3-pytest</exec_depend>

  <test_depend>eha_msgs</test_depend>
  <test_depend>std_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
