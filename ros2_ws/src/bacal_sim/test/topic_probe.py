"""Test helper process: record a few topics for a while and print them as JSON.

    python topic_probe.py SECONDS clock angle imu face [target=RAD]

``target=RAD`` also publishes RAD on ``/bacal/turntable/target`` once a second. Each record
carries the wall time of reception (time.monotonic) and the message fields the virtual-stand
tests look at. The SECONDS count from the first message of the first topic named (discovery can
take seconds on a busy machine), which must come within `FIRST_WITHIN_S`. Run it on the test's
ROS_DOMAIN_ID (the ``processes`` fixture).
"""

import json
import sys
import time

import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64, UInt8

LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)
SENSOR = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
#: Longest wait for the first message of the first topic named, s.
FIRST_WITHIN_S = 20.0


def _stamp(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def main() -> int:
    duration = float(sys.argv[1])
    targets = [float(a.split('=', 1)[1]) for a in sys.argv[2:] if a.startswith('target=')]
    names = [a for a in sys.argv[2:] if not a.startswith('target=')]
    wanted = set(names)
    rclpy.init()
    node = rclpy.create_node('bacal_sim_probe')
    target_pub = node.create_publisher(
        Float64, '/bacal/turntable/target', QoSProfile(depth=1,
                                                       reliability=ReliabilityPolicy.RELIABLE))
    last_target = 0.0
    out: dict[str, list] = {name: [] for name in wanted}

    def keep(name, record):
        out[name].append({'wall': time.monotonic(), **record})

    if 'clock' in wanted:
        node.create_subscription(Clock, '/clock', lambda m: keep(
            'clock', {'t': m.clock.sec + m.clock.nanosec * 1e-9}), 100)
    if 'face' in wanted:
        node.create_subscription(UInt8, '/bacal/run/face',
                                 lambda m: keep('face', {'face': m.data}), LATCHED)
    if 'angle' in wanted:
        node.create_subscription(JointState, '/bacal/turntable/angle', lambda m: keep(
            'angle', {'stamp': _stamp(m.header), 'position': list(m.position),
                      'velocity': list(m.velocity)}), SENSOR)
    if 'imu' in wanted:
        node.create_subscription(Imu, '/bacal/accel/specific_force', lambda m: keep(
            'imu', {'stamp': _stamp(m.header),
                    'a': [m.linear_acceleration.x, m.linear_acceleration.y,
                          m.linear_acceleration.z],
                    'cov': list(m.linear_acceleration_covariance)}), SENSOR)
    end = time.monotonic() + FIRST_WITHIN_S
    started = False
    try:
        while time.monotonic() < end:
            if not started and names and out[names[0]]:
                started = True
                end = out[names[0]][0]['wall'] + duration
            rclpy.spin_once(node, timeout_sec=0.05)
            if targets and time.monotonic() - last_target > 1.0 \
                    and target_pub.get_subscription_count() > 0:
                target_pub.publish(Float64(data=targets[0]))
                last_target = time.monotonic()
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    print(json.dumps(out))
    if names and not started:
        print(f'no {names[0]} message within {FIRST_WITHIN_S:g} s', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
