"""Print the messages of a topic as YAML: ``ros2 topic echo`` where ros2cli is absent.

The message type is taken from the graph; the subscription copies the publishers' durability and
reliability so that transient-local topics (``/bacal/run/face``, the result) are delivered too.
"""

import argparse
import sys
import time
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
import yaml

from bacal_ros.main import init, spin_until_stopped
from bacal_ros.msgtypes import message_class


def to_plain(value: Any) -> Any:
    """Convert a ROS message (or a field value) into plain Python types for YAML."""
    if hasattr(value, 'get_fields_and_field_types'):
        return {name: to_plain(getattr(value, name))
                for name in value.get_fields_and_field_types()}
    if isinstance(value, (list, tuple)) or type(value).__name__ in ('array', 'ndarray'):
        return [to_plain(v) for v in value]
    if isinstance(value, bytes):
        return list(value)
    if hasattr(value, 'item'):
        return value.item()
    return value


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='echo', description=__doc__.splitlines()[0])
    parser.add_argument('topic')
    parser.add_argument('--count', type=int, default=0, metavar='N',
                        help='exit after N messages (0: run until interrupted)')
    parser.add_argument('--once', action='store_const', const=1, dest='count',
                        help='exit after one message')
    parser.add_argument('--timeout', type=float, default=0.0, metavar='S',
                        help='fail if the messages have not arrived within S seconds (0: wait)')
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    stop = init()
    node = rclpy.create_node('bacal_echo')
    received = 0
    try:
        deadline = time.monotonic() + args.timeout if args.timeout > 0 else float('inf')
        infos: list[Any] = []
        while not infos:
            if stop:
                return 0
            infos = node.get_publishers_info_by_topic(args.topic)
            if time.monotonic() > deadline:
                print(f'echo: no publisher of {args.topic} within {args.timeout:g} s',
                      file=sys.stderr)
                return 1
            rclpy.spin_once(node, timeout_sec=0.05)
        qos = QoSProfile(depth=10)
        if all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos):
            qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
        if any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos):
            qos.reliability = ReliabilityPolicy.BEST_EFFORT

        def on_message(msg: Any) -> None:
            nonlocal received
            received += 1
            sys.stdout.write(yaml.safe_dump(to_plain(msg), sort_keys=False) + '---\n')
            sys.stdout.flush()

        try:
            cls = message_class(infos[0].topic_type)
        except ValueError as exc:
            print(f'echo: {args.topic}: {exc}', file=sys.stderr)
            return 1
        node.create_subscription(cls, args.topic, on_message, qos)

        def done() -> bool:
            return (args.count > 0 and received >= args.count) or time.monotonic() > deadline

        if spin_until_stopped(node, stop, done) or received >= args.count > 0:
            return 0
        print(f'echo: {received} of {args.count} messages on {args.topic} within '
              f'{args.timeout:g} s', file=sys.stderr)
        return 1
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
