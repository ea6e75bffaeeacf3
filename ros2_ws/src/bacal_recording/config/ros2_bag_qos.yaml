# QoS overrides for recording a bacal run with rosbag2 itself:
#   ros2 bag record ... --qos-profile-overrides-path <this file>
# Each key is a topic whose publisher keeps its last messages for late joiners (transient
# local). The override makes ros2 bag record subscribe transient-local too, so it receives
# what was published before it discovered the topic (the face set before the run, the run
# inputs of an estimator started first), whatever publishers it saw first.
/bacal/run/face:                    # face the block is mounted on (1, 2; 0 while re-mounting)
  {history: keep_last, depth: 1, reliability: reliable, durability: transient_local}
/bacal/run/face_request:            # the face the estimator asks the operator for
  {history: keep_last, depth: 1, reliability: reliable, durability: transient_local}
/bacal/run/next_angle:              # the table angle the plan wants next, rad
  {history: keep_last, depth: 1, reliability: reliable, durability: transient_local}
/bacal/run/status:                  # the run's state (YAML text)
  {history: keep_last, depth: 1, reliability: reliable, durability: transient_local}
/bacal/run/progress:                # plottable progress of the plan
  {history: keep_last, depth: 1, reliability: reliable, durability: transient_local}
/bacal/estimator/result:            # the calibration file text of the last estimate
  {history: keep_last, depth: 1, reliability: reliable, durability: transient_local}
/bacal/estimator/dwells:           # every dwell record, accepted or rejected: its whole history
  {history: keep_last, depth: 1000, reliability: reliable, durability: transient_local}
/bacal/estimator/run_inputs:        # every decision input of the live estimator: its whole history
  {history: keep_last, depth: 1000, reliability: reliable, durability: transient_local}
