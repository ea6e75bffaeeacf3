# The stand PC: the bacal graph on the real serial devices. Adjust the host device paths and
# point BACAL_STAND_CONFIG at the stand parameter file with the stand's attested values (it is
# required: compose refuses to start without it). Each run writes a new folder
# runs/<UTC date-time> in BACAL_DATA (default docker/data).
#   export BACAL_STAND_CONFIG=/path/to/stand.yaml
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
      - "${BACAL_STAND_CONFIG:?set BACAL_STAND_CONFIG to the stand parameter file}:/config/stand.yaml:ro"
      - "${BACAL_DATA:-./data}:/data"
    # The runner prompts the operator (next angle, re-mount, level readings).
    stdin_open: true
    tty: true
    # The stand runner (docker/entrypoint.sh): --config /config/stand.yaml, the two devices and
    # a new run folder below /data; further arguments (--drive, --timeout S) may follow.
    command: ["run"]
