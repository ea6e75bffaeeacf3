"""The recorder and player nodes: the ROS transport over bacal_core.recording."""
