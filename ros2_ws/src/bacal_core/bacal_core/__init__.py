"""bacal's method library: the two-face calibration without ROS.

Sub-packages by concern: ``run`` (dwells, plans, run logic and its records), ``method`` (step (a)
filter, solver, cross-check, diagnostics), ``uncertainty`` (covariance, envelope, plan design),
``files`` (calibration file, truth, YAML helpers), ``recording`` (rosbag2/MCAP reader and
writer), ``report``, ``tools`` (the command-line tools) and ``validation`` (Monte Carlo).
Nothing here imports rclpy or a ROS message package; ``docs/DESIGN.md`` has the layer map.
"""
