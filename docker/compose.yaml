# The stand PC: the bacal graph on the real serial devices. Adjust the host device paths and
# point BACAL_STAND_CONFIG at the stand parameter file (start from
# ros2_ws/src/bacal_bringup/config/stand.yaml and enter the stand's attested values).
#   docker compose -f docker/compose.yaml build
#   docker compose -f docker/compose.yaml run --rm stand            # interactive stand runner
services:
  stand:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: bacal:latest
    # DDS discovery and shared memory with other ROS 2 processes on the stand PC.
    network_mode: host
    ipc: host
    environment:
      ROS_DOMAIN_ID: "${ROS_DOMAIN_ID:-0}"
    devices:
      - "${BACAL_TURNTABLE_DEVICE:-/dev/ttyUSB0}:/dev/bacal-turntable"
      - "${BACAL_ACCEL_DEVICE:-/dev/ttyUSB1}:/dev/bacal-accel"
    volumes:
      - "${BACAL_STAND_CONFIG:-../ros2_ws/src/bacal_bringup/config/stand.yaml}:/config/stand.yaml:ro"
      - "${BACAL_DATA:-./data}:/data"
    # The runner prompts the operator (next angle, re-mount, level readings).
    stdin_open: true
    tty: true
    command: ["ros2", "run", "bacal_bringup", "run", "--config", "/config/stand.yaml",
              "--output", "/data/run", "--turntable-port", "/dev/bacal-turntable",
              "--accel-port", "/dev/bacal-accel"]
