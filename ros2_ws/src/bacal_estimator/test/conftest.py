"""The bacal test plugin (ROS domain per test, process fixtures), also under ``colcon test``."""

pytest_plugins = ['bacal_ros.testing']
