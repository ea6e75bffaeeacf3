<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>bacal_core</name>
  <version>0.1.0</version>
  <description>The two-face calibration method without ROS: model, solver, uncertainty, run logic, calibration file, rosbag2/MCAP recordings, replay and report.</description>
  <maintainer email="bacal@example.org">bacal developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- pip-only rosdep keys: filterpy; mcap-ros2-support, which brings mcap and zstandard -->
  <exec_depend>python3-filterpy-pip</exec_depend>
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- recordings decode with rosbags' CDR deserializer -->
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- the recordings of the tests are written and checked with the ROS serializer and rosbags -->
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>rclpy</test_depend>
  <test_depend>builtin_interfaces</test_depend>
  <test_depend>diagnostic_msgs</test_depend>
  <test_depend>sensor_msgs</test_depend>
  <test_depend>std_msgs</test_depend>
  <test_depend>visualization_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
