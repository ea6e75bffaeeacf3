# Parameters of the bacal recorder node (ros2 run bacal_recording recorder --ros-args
# --params-file recorder.yaml). Every parameter is read-only: set it at start.
bacal_recorder:
  ros__parameters:
    output_dir: ''                  # rosbag2 directory to create (must not exist); '' = rosbag2_YYYY_MM_DD-HH_MM_SS here
    topics: ['/bacal', '/diagnostics', '/rosout']  # topic names recorded, each with every topic under it
    discovery_period_s: 0.5         # how often the graph is searched for new topics, s
    flush_period_s: 1.0             # wall time after which the open chunk is written out, s (bounds the loss if killed)
    chunk_size_bytes: 262144        # uncompressed chunk size that closes a chunk early, bytes
    queue_depth: 1000               # subscription queue depth per topic, messages
    stand_params_file: ''           # stand parameter YAML stored in the recording; '' = the last --params-file given that launch_ros did not write
    scenario: ''                    # scenario of the run (name or YAML text) stored in the recording; '' = none
    stop_grace_s: 5.0               # after SIGINT/SIGTERM, record on until the drivers and the estimator left, at most this long, s
