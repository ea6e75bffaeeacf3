"""Test peer process for the recorder and play tests: publish contract topics, or listen.

``recording_peer.py publish --count N --rate HZ [--face F] [--wait S] [--hold S]`` publishes
the latched ``/bacal/run/face`` and ``/bacal/run/status`` first, waits up to S seconds for a
subscriber on the angle and Imu topics, then N angle readings (``position[0]`` =
index * 1e-3, ``header.stamp`` = wall time; velocity and effort cycle through empty and
one-element shapes), an Imu window every 10th, and a message on a topic the recorder must
ignore; it prints ``published N`` and holds its publishers for S seconds.

``recording_peer.py listen --duration S [--latched T]... TOPIC ...`` subscribes (transient-local
for the ``--latched`` topics) and prints one JSON document: per topic the list of messages
(angles: positions, face: data, clock: nanoseconds).
"""

import argparse
import json
import math
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String, UInt8

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
TYPES = {'/bacal/turntable/angle': JointState, '/bacal/accel/specific_force': Imu,
         '/bacal/run/face': UInt8, '/bacal/run/status': String, '/clock': Clock,
         '/bacal/estimator/result': String}


def publish(args: argparse.Namespace) -> None:
    node = Node('recording_peer_pub')
    face = node.create_publisher(UInt8, '/bacal/run/face', LATCHED)
    status = node.create_publisher(String, '/bacal/run/status', LATCHED)
    angle = node.create_publisher(JointState, '/bacal/turntable/angle', 100)
    imu = node.create_publisher(Imu, '/bacal/accel/specific_force', 100)
    other = node.create_publisher(String, '/not_bacal/chatter', 10)
    face.publish(UInt8(data=args.face))
    status.publish(String(data='state: test'))
    deadline = time.monotonic() + args.wait
    while time.monotonic() < deadline and not (angle.get_subscription_count()
                                               and imu.get_subscription_count()):
        time.sleep(0.05)
    period = 1.0 / args.rate
    start = time.monotonic()
    for i in range(args.count):
        now = time.time()
        # The shapes Fast-CDR's serialize_message pads oddly (empty float64[]): the wire
        # form must still decode with rosbags.
        velocity = [[0.0], [], [0.0]][i % 3]
        effort = [[], [], [math.nan]][i % 3]
        msg = JointState(name=['turntable'], position=[i * 1e-3], velocity=velocity,
                         effort=effort)
        msg.header.stamp.sec, nsec = divmod(int(now * 1e9), 1_000_000_000)
        msg.header.stamp.nanosec = nsec
        angle.publish(msg)
        if i % 10 == 0:
            window = Imu()
            window.header = msg.header
            window.linear_acceleration.z = 9.80665
            window.orientation_covariance[0] = -1.0
            window.angular_velocity_covariance[0] = -1.0
            imu.publish(window)
        other.publish(String(data='ignored'))
        time.sleep(max(0.0, start + (i + 1) * period - time.monotonic()))
    print(f'published {args.count}', flush=True)
    time.sleep(args.hold)
    node.destroy_node()


def listen(args: argparse.Namespace) -> None:
    node = Node('recording_peer_listen')
    got: dict[str, list] = {t: [] for t in args.topics}

    def keep(topic: str, msg) -> None:
        if isinstance(msg, JointState):
            got[topic].append(msg.position[0])
        elif isinstance(msg, Clock):
            got[topic].append(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)
        elif isinstance(msg, (UInt8, String)):
            got[topic].append(msg.data)
        else:
            got[topic].append(1)

    for topic in args.topics:
        qos = LATCHED if topic in args.latched else QoSProfile(depth=1000)
        node.create_subscription(TYPES[topic], topic, lambda m, t=topic: keep(t, m), qos)
    print('listening', flush=True)
    deadline = time.monotonic() + args.duration
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
        if args.until_all and all(got.values()):
            break
    print(json.dumps(got), flush=True)
    node.destroy_node()


def main() -> None:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest='mode', required=True)
    p = sub.add_parser('publish')
    p.add_argument('--count', type=int, default=100)
    p.add_argument('--rate', type=float, default=50.0)
    p.add_argument('--face', type=int, default=1)
    p.add_argument('--wait', type=float, default=0.0)
    p.add_argument('--hold', type=float, default=1.0)
    lis = sub.add_parser('listen')
    lis.add_argument('topics', nargs='+')
    lis.add_argument('--latched', action='append', default=[])
    lis.add_argument('--duration', type=float, default=5.0)
    lis.add_argument('--until-all', action='store_true',
                     help='stop as soon as every topic has delivered a message')
    args = parser.parse_args()
    rclpy.init()
    try:
        publish(args) if args.mode == 'publish' else listen(args)
    finally:
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
