#!/usr/bin/env bash
# Environment of the bacal image: apt ROS 2 Jazzy, bacal's venv, the built workspace.
set -eo pipefail
# shellcheck disable=SC1091
source /opt/ros/jazzy/setup.bash
# shellcheck disable=SC1091
source /opt/bacal/venv/bin/activate
# shellcheck disable=SC1091
source /opt/bacal/ros2_ws/install/setup.bash
exec "$@"
