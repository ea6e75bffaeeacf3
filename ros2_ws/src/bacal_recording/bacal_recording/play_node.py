"""Play a recording back onto its topics, with ``/clock``, at a chosen speed.

``play BAG [--speed N] [--topics T ...] [--clock-hz F] [--delay S] [--wait-for-subscribers S]
[--linger S] [--foxglove [HOST:]PORT]``

Each message is republished as the CDR bytes recorded, at wall time
``start + (log_time - first_log_time) / speed``, on a publisher with the recorded QoS
(transient-local where it was recorded so). ``/clock`` (``rosgraph_msgs/Clock``) carries the
recorded log time: published at ``--clock-hz`` of wall time and just before every message, so a
node started with ``use_sim_time: true`` sees the timeline of the original run. With
``--foxglove`` the player also serves every played message to the Foxglove app on a WebSocket
(`bacal_recording.foxglove_server`: loopback unless a host is given), stamped and timed with its
log time; give ``--delay`` the seconds a viewer needs to connect before the first message. Exit
status 0 on success; on failure one line on stderr.
"""

import argparse
import sys
import time
from typing import Any

import foxglove
import rclpy
from rclpy.exceptions import NotInitializedException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from bacal_core.recording.errors import BagError
from bacal_core.recording.metadata import TopicInfo
from bacal_core.recording.reader import Bag
from bacal_core.run.topics import CLOCK
from bacal_core.tools.cli import ArgumentParser
from bacal_recording import foxglove_server
from bacal_ros.main import init, StopRequest
from bacal_ros.msgtypes import message_class


def playback_qos(info: TopicInfo) -> QoSProfile:
    """Return the publisher QoS that reproduces what was recorded for ``info``."""
    offered = info.offered_qos_profiles
    depths = [int(q.get('depth', 0) or 0) for q in offered]
    reliable = not offered or any(q.get('reliability') == 'reliable' for q in offered)
    if info.transient_local:
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(depths + [1]),
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(depths + [100]),
                      reliability=(ReliabilityPolicy.RELIABLE if reliable
                                   else ReliabilityPolicy.BEST_EFFORT),
                      durability=DurabilityPolicy.VOLATILE)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = ArgumentParser(prog='play', description=__doc__.split('\n')[0])
    parser.add_argument('bag', help='rosbag2 recording: directory (MCAP or sqlite3, split or '
                        'not), or a .mcap or .db3 file')
    parser.add_argument('--speed', type=float, default=1.0,
                        help='playback speed, multiple of the recorded rate (default 1)')
    parser.add_argument('--topics', nargs='+', default=None,
                        help='play only these topics (default: all)')
    parser.add_argument('--clock-hz', type=float, default=50.0,
                        help='/clock publication rate in wall time, Hz (default 50; 0: only '
                             'with each message)')
    parser.add_argument('--delay', type=float, default=1.0,
                        help='wall seconds to wait after creating publishers, for discovery '
                             '(default 1)')
    parser.add_argument('--wait-for-subscribers', type=float, default=0.0, metavar='S',
                        help='after --delay, wait up to S wall seconds until every topic has a '
                             'subscriber (default 0: do not wait)')
    parser.add_argument('--linger', type=float, default=1.0,
                        help='wall seconds to keep publishers alive after the last message '
                             '(default 1)')
    foxglove_server.add_option(parser, 'the playback')
    args = parser.parse_args(argv)
    if not args.speed > 0:
        parser.error(f'--speed must be > 0, got {args.speed}')
    if args.clock_hz < 0:
        parser.error(f'--clock-hz must be >= 0, got {args.clock_hz}')
    if args.delay < 0 or args.linger < 0 or args.wait_for_subscribers < 0:
        parser.error('--delay, --wait-for-subscribers and --linger must be >= 0')
    return args


class Player(Node):
    """Republish a recording."""

    def __init__(self, recording: Bag, topics: list[str] | None,
                 stop: StopRequest | None = None) -> None:
        super().__init__('bacal_play')
        self.recording = recording
        self.stop = stop
        infos = recording.topics
        if topics is not None:
            unknown = sorted(set(topics) - set(infos))
            if unknown:
                raise BagError(recording.path, 'not recorded: ' + ', '.join(unknown))
            infos = {t: infos[t] for t in topics}
        self.publishers_by_topic: dict[str, Any] = {}
        self.skipped: dict[str, int] = {}
        for name, info in infos.items():
            if name == CLOCK:
                continue
            try:
                cls = message_class(info.type_name)
            except ValueError as exc:
                self.get_logger().warning(f'{name}: {exc}; its messages are not played')
                self.skipped[name] = 0
                continue
            self.publishers_by_topic[name] = self.create_publisher(cls, name,
                                                                   playback_qos(info))
        self.clock_pub = self.create_publisher(Clock, CLOCK, 10)
        self.last_clock = -1
        self.viewer: foxglove.WebSocketServer | None = None
        self.viewer_sinks = foxglove.Context()  # closes its channels when collected
        self.viewer_channels: dict[str, foxglove.Channel] = {}

    def serve(self, address: str) -> None:
        """Serve every played topic to Foxglove clients on ``address`` ([HOST:]PORT)."""
        for name in self.publishers_by_topic:
            self.viewer_channels[name] = foxglove_server.ros2_channel(
                name, self.recording.topics[name].type_name, self.viewer_sinks)
        self.viewer = foxglove_server.start(address, self.viewer_sinks)
        self.get_logger().info(f'Foxglove WebSocket server on ws://{address}')

    def going(self) -> bool:
        """Tell whether playback may go on: no stop request, context valid."""
        return not self.stop and rclpy.ok()

    def wait_for_subscribers(self, timeout: float) -> list[str]:
        """Wait until every topic has a subscriber; return the topics still without one."""
        deadline = time.monotonic() + timeout
        while True:
            lonely = [t for t, p in self.publishers_by_topic.items()
                      if p.get_subscription_count() == 0]
            if not lonely or time.monotonic() >= deadline or not self.going():
                return lonely
            time.sleep(0.05)

    def publish_clock(self, t_ns: int) -> None:
        if t_ns <= self.last_clock:
            return
        self.last_clock = t_ns
        if self.viewer is not None:
            self.viewer.broadcast_time(t_ns)
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
        self.clock_pub.publish(msg)

    def play(self, speed: float, clock_hz: float) -> int:
        """Publish every message on time; return how many were published."""
        clock_period = 1.0 / clock_hz if clock_hz > 0 else None
        wanted = list(self.publishers_by_topic) + list(self.skipped)
        start_wall: float | None = None
        first = 0
        sent = 0
        next_clock = 0.0
        for raw in self.recording.raw_messages(wanted):
            if not self.going():
                break
            if start_wall is None:
                start_wall, first = time.monotonic(), raw.log_time_ns
                next_clock = start_wall
            due = start_wall + (raw.log_time_ns - first) / 1e9 / speed
            while True:
                now = time.monotonic()
                if clock_period is not None and now >= next_clock:
                    # Never ahead of the message due next: its own tick is its log time.
                    self.publish_clock(min(raw.log_time_ns,
                                           first + int((now - start_wall) * speed * 1e9)))
                    next_clock += clock_period * max(1, int((now - next_clock) / clock_period))
                if now >= due or not self.going():
                    break
                wake = due if clock_period is None else min(due, next_clock)
                time.sleep(max(0.0, min(wake - now, 0.05)))
            if not self.going():
                break
            self.publish_clock(raw.log_time_ns)
            publisher = self.publishers_by_topic.get(raw.topic)
            if publisher is None:
                self.skipped[raw.topic] += 1
                continue
            publisher.publish(raw.data)
            channel = self.viewer_channels.get(raw.topic)
            if channel is not None:
                channel.log(raw.data, log_time=raw.log_time_ns)
            sent += 1
        return sent


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    stop = init()
    node = None
    try:
        recording = Bag(args.bag)
        node = Player(recording, args.topics, stop)
        if args.foxglove is not None:
            node.serve(args.foxglove)
        deadline = time.monotonic() + args.delay
        while node.going() and time.monotonic() < deadline:
            time.sleep(0.05)
        if args.wait_for_subscribers > 0:
            lonely = node.wait_for_subscribers(args.wait_for_subscribers)
            if lonely and node.going():
                node.get_logger().warning(f'no subscriber after {args.wait_for_subscribers:g} '
                                          f's on: {", ".join(lonely)}; playing anyway')
        node.get_logger().info(f'playing {args.bag} at speed {args.speed:g}: '
                               + ', '.join(node.publishers_by_topic))
        sent = node.play(args.speed, args.clock_hz)
        for warning in recording.warnings:
            node.get_logger().warning(warning)
        for topic, n in node.skipped.items():
            node.get_logger().warning(f'{topic}: {n} messages not played (type not installed)')
        if not node.going():
            print(f'play: stopped after {sent} messages', file=sys.stderr)
            return 0
        node.get_logger().info(f'played {sent} messages of {args.bag} at speed {args.speed:g}')
        deadline = time.monotonic() + args.linger
        while node.going() and time.monotonic() < deadline:
            time.sleep(0.05)
    except (KeyboardInterrupt, ExternalShutdownException, NotInitializedException):
        pass
    except (BagError, foxglove_server.ServeError) as exc:
        print(f'play: {exc}', file=sys.stderr)
        return 1
    finally:
        if node is not None and node.viewer is not None:
            node.viewer.stop()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
