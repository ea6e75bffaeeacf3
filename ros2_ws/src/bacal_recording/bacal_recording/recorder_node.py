"""Recorder node: every ``/bacal`` topic and ``/diagnostics`` into a rosbag2 directory.

Topics are discovered periodically; each is subscribed raw (CDR bytes as received) with a QoS that
matches its publishers (transient-local when they all offer it, so latched state such as
``/bacal/run/face`` is caught even when published before the recorder started). The recording is
written by ``bacal_core.recording.writer``: metadata.yaml version 9 and one MCAP file, with
the stand parameters, the software version and the scenario in its metadata. The open chunk is
closed every ``flush_period_s`` of wall time, so a recorder killed hard loses at most that much; on
SIGINT/SIGTERM the file is finished (summary, footer, metadata.yaml).
"""

import datetime
import functools
from pathlib import Path
import sys
from typing import Any, Iterable, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)

from bacal_core.provenance import software_version
from bacal_core.recording.errors import BagError
from bacal_core.recording.writer import BagWriter
from bacal_ros import main as ros_main
from bacal_ros.msgtypes import message_class

DEFAULT_TOPICS = ['/bacal', '/diagnostics']
MAX_PENDING = 10000


def _duration_dict(duration: Duration) -> dict:
    ns = duration.nanoseconds
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def qos_to_dict(qos: QoSProfile) -> dict:
    """Convert an offered QoS profile to the rosbag2 version 9 mapping (TopicInfo form)."""
    return {
        'history': HistoryPolicy(qos.history).name.lower(),
        'depth': int(qos.depth),
        'reliability': ReliabilityPolicy(qos.reliability).name.lower(),
        'durability': DurabilityPolicy(qos.durability).name.lower(),
        'deadline': _duration_dict(qos.deadline),
        'lifespan': _duration_dict(qos.lifespan),
        'liveliness': LivelinessPolicy(qos.liveliness).name.lower(),
        'liveliness_lease_duration': _duration_dict(qos.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions),
    }


def matching_qos(offered: Iterable[dict], depth: int) -> QoSProfile:
    """Return a QoS that receives from every offering publisher (rosbag2's adaptive rule).

    Transient-local only when every publisher offers it, reliable only when every publisher is
    reliable; otherwise the weaker policy, which is compatible with all of them.
    """
    offered = list(offered)
    latched = bool(offered) and all(q.get('durability') == 'transient_local' for q in offered)
    reliable = all(q.get('reliability') == 'reliable' for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def params_files_from_args(argv: list[str]) -> list[str]:
    """Return the ``--params-file`` paths among the ROS arguments of a command line."""
    files, in_ros = [], False
    for i, arg in enumerate(argv):
        if arg == '--ros-args':
            in_ros = True
        elif arg == '--':
            in_ros = False
        elif in_ros and arg == '--params-file' and i + 1 < len(argv):
            files.append(argv[i + 1])
    return files


def wanted(topic: str, prefixes: Iterable[str]) -> bool:
    """Tell whether ``topic`` is one of ``prefixes`` or lies under one of them."""
    return any(topic == p or topic.startswith(p.rstrip('/') + '/') for p in prefixes)


class RecorderNode(Node):
    """Record the bacal graph into a rosbag2 directory."""

    def __init__(self) -> None:
        super().__init__('bacal_recorder')
        self.output = self._param(
            'output_dir', '', ParameterType.PARAMETER_STRING,
            'rosbag2 directory to create (must not exist); empty: '
            'rosbag2_YYYY_MM_DD-HH_MM_SS in the working directory')
        self.prefixes = self._param(
            'topics', DEFAULT_TOPICS, ParameterType.PARAMETER_STRING_ARRAY,
            'topic names recorded, with every topic under them')
        bad = [t for t in self.prefixes if not t.startswith('/')]
        if not self.prefixes or bad:
            raise ValueError(f'topics must be absolute topic names (at least one), got '
                             f'{list(self.prefixes)!r}')
        period = self._param(
            'discovery_period_s', 0.5, ParameterType.PARAMETER_DOUBLE,
            'how often the graph is searched for new topics, s',
            FloatingPointRange(from_value=0.05, to_value=10.0))
        flush = self._param(
            'flush_period_s', 1.0, ParameterType.PARAMETER_DOUBLE,
            'wall time after which the open chunk is closed and written, s (bounds the loss '
            'of a recorder killed hard)',
            FloatingPointRange(from_value=0.1, to_value=60.0))
        chunk = self._param(
            'chunk_size_bytes', 262144, ParameterType.PARAMETER_INTEGER,
            'uncompressed size at which a chunk is closed early, bytes',
            None, IntegerRange(from_value=1024, to_value=64 * 1024 * 1024))
        self.depth = self._param(
            'queue_depth', 1000, ParameterType.PARAMETER_INTEGER,
            'subscription queue depth per topic, messages',
            None, IntegerRange(from_value=1, to_value=100000))
        params_file = self._param(
            'stand_params_file', '', ParameterType.PARAMETER_STRING,
            'stand parameter YAML (the file the estimator reads) stored in the recording; '
            'empty: the --params-file given to this node, if any')
        scenario = self._param(
            'scenario', '', ParameterType.PARAMETER_STRING,
            'scenario of the run (name or YAML text) stored in the recording; empty: none')
        custom = {'software_version': software_version(),
                  'recorder': 'bacal_recording/recorder',
                  'started_utc': datetime.datetime.now(datetime.timezone.utc).isoformat()}
        if not params_file:
            given = params_files_from_args(sys.argv)
            params_file = given[-1] if given else ''
        if params_file:
            try:
                custom['stand_parameters'] = Path(params_file).read_text()
            except (OSError, UnicodeDecodeError) as exc:
                raise ValueError(f'stand_params_file {params_file!r} cannot be read: '
                                 f'{exc}') from None
            custom['stand_params_file'] = str(Path(params_file).resolve())
        if scenario:
            custom['scenario'] = scenario
        if not self.output:
            stamp = datetime.datetime.now().strftime('%Y_%m_%d-%H_%M_%S')
            self.output = f'rosbag2_{stamp}'
        self.writer = BagWriter(self.output, chunk_size=chunk, custom_data=custom,
                                library=f'bacal-recorder {custom["software_version"]}')
        self.subscriptions_by_topic: dict[str, Any] = {}
        self.skipped: dict[str, str] = {}
        self.pending: list[tuple[str, bytes]] = []
        self.dropped_pending = 0
        self.flushes = 0
        self.closed = False
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(period, self.discover, clock=wall)
        self.create_timer(flush, self.flush, clock=wall)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(1.0, self.publish_diagnostics, clock=wall)
        self.get_logger().info(f'recording {", ".join(self.prefixes)} into '
                               f'{self.writer.directory}')
        self.discover()

    def _param(self, name: str, default: Any, kind: int, description: str,
               float_range: Optional[FloatingPointRange] = None,
               int_range: Optional[IntegerRange] = None) -> Any:
        descriptor = ParameterDescriptor(name=name, type=kind, description=description,
                                         read_only=True)
        if float_range is not None:
            descriptor.floating_point_range = [float_range]
        if int_range is not None:
            descriptor.integer_range = [int_range]
        return self.declare_parameter(name, default, descriptor).value

    def discover(self) -> None:
        """Subscribe to every new wanted topic that has a publisher."""
        for name, types in self.get_topic_names_and_types():
            if name in self.subscriptions_by_topic or not wanted(name, self.prefixes):
                continue
            if len(types) != 1:
                self._skip(name, f'published with several types {types}; not recorded')
                continue
            publishers = [p for p in self.get_publishers_info_by_topic(name)
                          if p.node_name != self.get_name()
                          or p.node_namespace != self.get_namespace()]
            if not publishers:
                continue
            type_name = types[0]
            try:
                cls = message_class(type_name)
                offered = [qos_to_dict(p.qos_profile) for p in publishers]
                self.writer.add_topic(name, type_name, offered)
            except ValueError as exc:
                self._skip(name, str(exc))
                continue
            sub = self.create_subscription(
                cls, name, functools.partial(self.on_message, name),
                matching_qos(offered, self.depth), raw=True)
            self.subscriptions_by_topic[name] = sub
            self.get_logger().info(f'recording {name} ({type_name}, '
                                   f'{offered[0]["durability"]})')

    def _skip(self, name: str, reason: str) -> None:
        if self.skipped.get(name) != reason:
            self.skipped[name] = reason
            self.get_logger().warning(f'{name}: {reason}')

    def on_message(self, topic: str, data: bytes) -> None:
        """Write one received message, stamped with the node clock (sim time when used)."""
        now = self.get_clock().now().nanoseconds
        if now == 0:
            # use_sim_time and no /clock yet: hold the message until time starts.
            if len(self.pending) < MAX_PENDING:
                self.pending.append((topic, data))
            else:
                self.dropped_pending += 1
                self.get_logger().warning(
                    f'no /clock yet: dropped {self.dropped_pending} messages beyond '
                    f'{MAX_PENDING} held', throttle_duration_sec=5.0)
            return
        if self.pending:
            for held_topic, held in self.pending:
                self.writer.write(held_topic, now, held)
            self.pending.clear()
        self.writer.write(topic, now, data)

    def flush(self) -> None:
        """Close the open chunk (time-based flush)."""
        if not self.closed:
            self.writer.flush()
            self.flushes += 1

    def publish_diagnostics(self) -> None:
        if not rclpy.ok():
            return
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if self.skipped or self.dropped_pending
            else DiagnosticStatus.OK,
            name='bacal_recorder', hardware_id=str(self.writer.directory),
            message=(f'{len(self.skipped)} topics not recorded' if self.skipped
                     else 'recording'),
            values=[KeyValue(key='topics', value=str(len(self.subscriptions_by_topic))),
                    KeyValue(key='messages', value=str(self.writer.message_count)),
                    KeyValue(key='flushes', value=str(self.flushes)),
                    KeyValue(key='dropped_before_clock', value=str(self.dropped_pending))])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)

    def close(self) -> None:
        """Finish the recording (summary, footer, metadata.yaml)."""
        if self.closed:
            return
        self.closed = True
        if self.pending:
            for topic, data in self.pending:
                self.writer.write(topic, 0, data)
            self.pending.clear()
        self.writer.close()
        counts = ', '.join(f'{t.name}: {t.message_count}' for t in self.writer.topics.values())
        print(f'[{self.get_name()}] recording finished in {self.writer.directory}: '
              f'{self.writer.message_count} messages ({counts or "none"})', file=sys.stderr,
              flush=True)


def main(args: Optional[list[str]] = None) -> int:
    stop = ros_main.init(args)
    node = None
    try:
        node = RecorderNode()
        ros_main.spin_until_stopped(node, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, BagError) as exc:
        print(f'recorder: {exc}', file=sys.stderr)
        return 1
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
