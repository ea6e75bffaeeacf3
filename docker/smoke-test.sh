#!/usr/bin/env bash
# Smoke test of the bacal image, for a machine with a Docker engine (the stand PC). From the
# repository root:  docker/smoke-test.sh [--skip-native]
#   1. builds the image (docker/Dockerfile) as $BACAL_SMOKE_IMAGE (default bacal:smoke);
#   2. the default command (the stand runner) refuses to start without a stand file, one line;
#   3. the demo twice into one data volume: two new run folders, each with a calibration file,
#      a report and a recording;
#   4. the package tests (colcon test) inside the image;
#   5. unless --skip-native: the README's native install in a plain ros:jazzy-ros-base
#      container (rosdep install, colcon build, colcon test on a copy of ros2_ws/src).
# Prints one line per step and ends with "smoke-test: passed", or stops at the first failure.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
IMAGE="${BACAL_SMOKE_IMAGE:-bacal:smoke}"
# The packages whose tests colcon test runs (README, Native install on ROS 2 Jazzy).
PACKAGES=(bacal_ros bacal_turntable bacal_accel bacal_estimator bacal_recording bacal_sim
  bacal_bringup bacal_core)
NATIVE=1
[[ "${1:-}" == --skip-native ]] && NATIVE=0

step() {
  echo "smoke-test: $*" >&2
}

fail() {
  echo "smoke-test: FAIL: $*" >&2
  exit 1
}

command -v docker >/dev/null || fail "no docker command on this machine"
DATA="$(mktemp -d)"
# The container writes as root: remove its files from inside the image.
cleanup() {
  docker run --rm -v "$DATA:/data" --entrypoint /bin/rm "$IMAGE" -rf /data/demo-output \
    >/dev/null 2>&1 || true
  rm -rf "$DATA"
}
trap cleanup EXIT

step "building $IMAGE"
docker build -q -f "$ROOT/docker/Dockerfile" -t "$IMAGE" "$ROOT" >/dev/null

step "the stand runner without a stand file refuses to start"
set +e
err="$(docker run --rm "$IMAGE" 2>&1 >/dev/null)"
status=$?
set -e
[[ $status -eq 2 ]] || fail "without a stand file the container exited with $status, not 2"
[[ "$(printf '%s\n' "$err" | wc -l)" -eq 1 && "$err" == *"no stand file"* ]] \
  || fail "without a stand file the container said: $err"

for i in 1 2; do
  step "demo $i of 2 (short scenario) into the data volume"
  docker run --rm -v "$DATA:/data" "$IMAGE" \
    ros2 run bacal_bringup demo --scenario short --speed 60 >"$DATA/demo-$i.log" 2>&1 \
    || fail "demo $i failed: $(tail -n 20 "$DATA/demo-$i.log")"
done
mapfile -t runs < <(find "$DATA/demo-output" -mindepth 1 -maxdepth 1 -type d | sort)
[[ ${#runs[@]} -eq 2 ]] || fail "expected 2 run folders in the data volume, found ${#runs[@]}"
for run in "${runs[@]}"; do
  for path in calibration.yaml report.html recording/metadata.yaml stand.yaml; do
    [[ -s "$run/$path" ]] || fail "$run/$path is missing or empty"
  done
  grep -q '^format: bacal-calibration/1' "$run/calibration.yaml" \
    || fail "$run/calibration.yaml is not a bacal-calibration/1 file"
done

step "package tests (colcon test) in the image"
docker run --rm "$IMAGE" bash -c "
  cd /opt/bacal/ros2_ws &&
  python -m colcon test --build-base /tmp/build --test-result-base /tmp/results \
    --event-handlers console_direct- --packages-select ${PACKAGES[*]} >/tmp/test.log 2>&1;
  python -m colcon test-result --test-result-base /tmp/results --verbose" \
  || fail "colcon test in the image failed (above)"

if [[ $NATIVE -eq 1 ]]; then
  step "native install (README): rosdep install, colcon build, colcon test on ros:jazzy-ros-base"
  docker run --rm -v "$ROOT/ros2_ws/src:/src:ro" ros:jazzy-ros-base bash -c "
    set -e
    mkdir -p /ws && cp -r /src /ws/src && cd /ws
    export PIP_BREAK_SYSTEM_PACKAGES=1
    apt-get update -qq
    apt-get install -y -qq python3-pip >/dev/null
    rosdep update -q --rosdistro jazzy >/dev/null
    rosdep install -q --from-paths src --ignore-src -y >/dev/null
    pip install -q foxglove-sdk
    source /opt/ros/jazzy/setup.bash
    colcon build --event-handlers console_direct- >/dev/null
    source install/setup.bash
    colcon test --event-handlers console_direct- --packages-select ${PACKAGES[*]} >/dev/null 2>&1 || true
    colcon test-result --verbose" \
    || fail "the native install failed (above)"
fi
step "passed"
