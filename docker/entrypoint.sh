#!/usr/bin/env bash
# Environment of the bacal image: apt ROS 2 Jazzy, bacal's venv, the built workspace.
#   run [ARGS...]   the stand runner (the default command) on the stand file mounted at
#                   $BACAL_STAND_FILE and the serial devices /dev/bacal-turntable and
#                   /dev/bacal-accel; without the stand file it refuses to start, with one line
#   CMD [ARGS...]   any other command, in that environment (ros2 run bacal_bringup demo, ...)
# Runs are written below the working directory, the data volume /data: one new folder each.
set -eo pipefail
# shellcheck disable=SC1091
source /opt/ros/jazzy/setup.bash
# shellcheck disable=SC1091
source /opt/bacal/venv/bin/activate
# shellcheck disable=SC1091
source /opt/bacal/ros2_ws/install/setup.bash

if [[ $# -eq 0 || "$1" == run ]]; then
  [[ $# -gt 0 ]] && shift
  stand="${BACAL_STAND_FILE:-/config/stand.yaml}"
  if [[ ! -f "$stand" ]]; then
    echo "bacal: no stand file at $stand: mount the stand's parameter file there" \
      "(compose: BACAL_STAND_CONFIG=/path/stand.yaml; docker run: -v /path/stand.yaml:$stand:ro)" >&2
    exit 2
  fi
  exec ros2 run bacal_bringup run --config "$stand" --turntable-port /dev/bacal-turntable \
    --accel-port /dev/bacal-accel "$@"
fi
exec "$@"
