"""Operator tool: tell the graph on which face of the bracket the block is mounted.

``ros2 run bacal_bringup set_face 2`` publishes 2 on ``/bacal/run/face`` (transient-local, depth
1, as the contract fixes), waits until every matched subscriber has acknowledged it and exits.
0 means the block is off the bracket (re-mounting); data recorded while 0 is never used.
"""

import argparse
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import UInt8

from bacal_ros import main as ros_main

FACE_TOPIC = '/bacal/run/face'
FACE_QOS = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                      reliability=ReliabilityPolicy.RELIABLE)


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='set_face', description=__doc__.splitlines()[0])
    parser.add_argument('face', type=int, choices=(0, 1, 2),
                        help='1 or 2: mounted on that face and ready; 0: not mounted')
    parser.add_argument('--wait', type=float, default=10.0, metavar='S',
                        help='seconds to wait for a subscriber to acknowledge (default 10)')
    parser.add_argument('--min-subscribers', type=int, default=1, metavar='N',
                        help='subscribers that must be matched before publishing (default 1)')
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    stop = ros_main.init()
    node = rclpy.create_node('bacal_set_face')
    try:
        publisher = node.create_publisher(UInt8, FACE_TOPIC, FACE_QOS)
        deadline = time.monotonic() + args.wait
        while publisher.get_subscription_count() < args.min_subscribers:
            if stop:
                return 130
            if time.monotonic() > deadline:
                print(f'set_face: no subscriber on {FACE_TOPIC} within {args.wait:g} s '
                      f'({publisher.get_subscription_count()} of {args.min_subscribers}); '
                      'is the estimator running on this ROS_DOMAIN_ID?', file=sys.stderr)
                return 1
            rclpy.spin_once(node, timeout_sec=0.05)
        matched = publisher.get_subscription_count()
        publisher.publish(UInt8(data=args.face))
        remaining = max(0.1, deadline - time.monotonic())
        acked = publisher.wait_for_all_acked(rclpy.duration.Duration(seconds=remaining))
        if not acked and stop:
            return 130
        if not acked:
            print(f'set_face: face {args.face} published but not acknowledged within '
                  f'{args.wait:g} s', file=sys.stderr)
            return 1
        print(f'face {args.face} delivered to {matched} subscriber(s)')
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
