"""rosbag2 recordings (MCAP storage) read and written without ROS."""
