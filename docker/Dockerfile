# bacal on a stand PC: ROS 2 Jazzy from the official image (Ubuntu 24.04, Python 3.12), bacal's
# pinned Python dependencies in a venv over the apt ROS (PEP 668), the workspace built with the
# venv's Python so every installed executable runs in that venv.
# Build from the repository root:  docker build -f docker/Dockerfile -t bacal .
# Every run writes into the data volume /data, a new folder per run (runs/<UTC date-time>,
# demo-output/<UTC date-time>); the default command, the stand runner, needs the stand file
# mounted at /config/stand.yaml and refuses to start without it (docker/entrypoint.sh).
FROM ros:jazzy-ros-base

SHELL ["/bin/bash", "-o", "pipefail", "-c"]

# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends \
        python3-venv \
        python3-pip \
        python3-colcon-common-extensions \
        python3-numpy \
        ros-jazzy-launch-ros \
        ros-jazzy-lifecycle-msgs \
        ros-jazzy-rosbag2-storage-mcap \
        ros-jazzy-rosgraph-msgs \
        ros-jazzy-sensor-msgs \
        ros-jazzy-diagnostic-msgs \
        ros-jazzy-std-srvs \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/bacal

# The lock pins the PyPI ros-jazzy-* wheels and colcon for machines without apt ROS; here apt
# provides those, so only the rest of the lock is installed, at the same versions. numpy too
# comes from apt (1.26): the apt message packages' C support is built against it and does not
# load under a numpy 2 from the venv (the lock's scipy and matplotlib accept 1.26).
COPY requirements.lock .
RUN python3 -m venv --system-site-packages /opt/bacal/venv \
    && grep -vE '^(ros-|colcon-|catkin-pkg|empy|lark-parser|setuptools|numpy)==' \
        requirements.lock \
        > /tmp/requirements.txt \
    && /opt/bacal/venv/bin/pip install --no-cache-dir --no-deps -r /tmp/requirements.txt \
    && rm /tmp/requirements.txt

COPY ros2_ws/src /opt/bacal/ros2_ws/src
WORKDIR /opt/bacal/ros2_ws
RUN source /opt/ros/jazzy/setup.bash \
    && /opt/bacal/venv/bin/python -m colcon build \
    && rm -rf build log
WORKDIR /opt/bacal

COPY docker/entrypoint.sh /usr/local/bin/bacal-entrypoint
ENV BACAL_STAND_FILE=/config/stand.yaml
VOLUME ["/data"]
# The runs' default output folders are relative to the working directory: the data volume.
WORKDIR /data
ENTRYPOINT ["/usr/local/bin/bacal-entrypoint"]
CMD ["run"]
