"""The bacal test plugin (ROS domain per test, process fixtures), also under ``colcon test``."""

import sys

# From the checkout the repository's conftest.py has registered it already (and pytest refuses
# pytest_plugins in a conftest it finds only while collecting, as for `pytest ros2_ws/src`).
if 'bacal_ros.testing' not in sys.modules:
    pytest_plugins = ['bacal_ros.testing']
