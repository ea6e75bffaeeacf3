<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>bacal_bringup</name>
  <version>0.1.0</version>
  <description>Launch files, stand configurations, operator tools and the stand runner for bacal.</description>
  <maintainer email="bacal@example.org">bacal developers</maintainer>
  <license>Apache-2.0</license>

  <!-- the graph starts the executables of every package -->
  <exec_depend>bacal_turntable</exec_depend>
  <exec_depend>bacal_accel</exec_depend>
  <exec_depend>bacal_recording</exec_depend>
  <exec_depend>bacal_estimator</exec_depend>
  <exec_depend>bacal_sim</exec_depend>
  <exec_depend>bacal_core</exec_depend>
  <exec_depend>bacal_ros</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-numpy</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
