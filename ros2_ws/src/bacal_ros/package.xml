<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>bacal_ros</name>
  <version>0.1.0</version>
  <description>ROS 2 binding of bacal_core shared by every bacal node: signal-safe main loop, parameters declared from spec tables, QoS profiles, topic names, diagnostics.</description>
  <maintainer email="bacal@example.org">bacal developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>bacal_core</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- bacal_ros.testing is the pytest plugin of the package tests -->
  <exec_depend>python3-pytest</exec_depend>

  <test_depend>std_msgs</test_depend>
  <test_depend>std_srvs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
