"""Recorder node: every ``/bacal`` topic, ``/diagnostics`` and ``/rosout`` into a rosbag2 folder.

The contract topics and the project's own, ``/diagnostics`` and ``/rosout`` are subscribed from
the start with their known types and QoS (``bacal_core.recording.selection.KNOWN_TOPICS``), so
nothing published before the first discovery is lost and latched state such as
``/bacal/run/face`` is caught even when published before the recorder started. Other topics
under ``topics`` are discovered periodically; each is subscribed with a QoS that matches its
publishers (transient-local when they all offer it). Every subscription is raw (CDR bytes as
received). A topic enters the recording when discovery finds a publisher (with the QoS they
offer) or with its first message. The recording is written by ``bacal_core.recording.writer``:
metadata.yaml version 9 and one MCAP file, with the stand parameters (never a parameter file
``launch_ros`` wrote), the software version and the scenario in its metadata
(``bacal_core.recording.selection``). The open chunk is closed every ``flush_period_s`` of wall
time, so a recorder killed hard loses at most that much; on SIGINT/SIGTERM the file is finished
(summary, footer, metadata.yaml). A bad parameter ends the recorder with status 2 and one line.

With ``resume`` (the supervisor sets it when it restarts a recorder that died) an unfinished
``output_dir`` is continued with the next file of the split layout (``writer``): the latched
topics come again from their publishers, what was published on the volatile ones while no
recorder ran is lost (docs/reliability.md).

A write the file system refuses (disk full, quota, file size limit) ends the recorder with
status 6 (`writer.DISK_FULL_EXIT`) and one line naming the file and the space left; what was
flushed before stays readable. The supervisor does not restart it: ``demo`` and ``run`` stop
the run with the same status and line.
"""

import datetime
import functools
import sys
from typing import Any, Iterable

from diagnostic_msgs.msg import DiagnosticArray
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, qos_profile_sensor_data,
                       QoSProfile, ReliabilityPolicy)

from bacal_core.recording import selection
from bacal_core.recording.errors import BagError
from bacal_core.recording.writer import BagWriteError, BagWriter, DISK_FULL_EXIT
from bacal_core.run import topics
from bacal_core.spec import ParameterSpec
from bacal_recording.linger import linger
from bacal_ros import diagnostics, params, qos
from bacal_ros import main as ros_main
from bacal_ros.msgtypes import message_class

#: Messages held while the node clock is still zero (sim time before the first /clock).
MAX_PENDING = 10000
#: What rcl gives every node's ``/rosout`` publisher (rcl's ``qos_profile_rosout_default``).
ROSOUT = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL, lifespan=Duration(seconds=10))
#: The QoS each kind of ``selection.KNOWN_TOPICS`` is published with.
KNOWN_QOS = {'data': qos.DATA, 'events': qos.EVENTS, 'command': qos.COMMAND,
             'latched': qos.LATCHED, 'history': qos.HISTORY, 'diagnostics': qos.DIAGNOSTICS,
             'sensor_data': qos_profile_sensor_data, 'rosout': ROSOUT}
#: The recorder's parameters (read-only: set them at start).
PARAMETERS = (
    ParameterSpec('topics', 'string_array', list(selection.DEFAULT_TOPICS), 'topic names '
                  'recorded, with every topic under them (absolute names)'),
    ParameterSpec('output_dir', 'string', '', 'rosbag2 directory to create (must not exist); '
                  'empty: rosbag2_YYYY_MM_DD-HH_MM_SS in the working directory'),
    ParameterSpec('discovery_period_s', 'double', 0.5, 'how often the graph is searched for '
                  'new topics, s', 's', 0.05, 10.0),
    ParameterSpec('flush_period_s', 'double', 1.0, 'wall time after which the open chunk is '
                  'closed and written, s (bounds the loss of a recorder killed hard)',
                  's', 0.1, 60.0),
    ParameterSpec('chunk_size_bytes', 'integer', 262144, 'uncompressed size at which a chunk '
                  'is closed early, bytes', 'bytes', 1024, 64 * 1024 * 1024),
    ParameterSpec('queue_depth', 'integer', 1000, 'subscription queue depth per topic, '
                  'messages', 'messages', 1, 100000),
    ParameterSpec('stand_params_file', 'string', '', 'stand parameter YAML (the file the '
                  'estimator reads) stored in the recording; empty: the last --params-file '
                  'given to this node that launch_ros did not write, if any'),
    ParameterSpec('scenario', 'string', '', 'scenario of the run (name or YAML text) stored '
                  'in the recording; empty: none'),
    ParameterSpec('resume', 'bool', False, 'continue an unfinished recording in output_dir '
                  '(its recorder died) with a new file instead of refusing an existing '
                  'directory'),
    ParameterSpec('stop_grace_s', 'double', 5.0, 'after SIGINT/SIGTERM, record on until no '
                  "other node publishes the drivers' or the estimator's topics, at most this "
                  'long, s (bacal_recording.linger)', 's', 0.0, 60.0),
)


def _duration_dict(duration: Duration) -> dict:
    ns = duration.nanoseconds
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def qos_to_dict(profile: QoSProfile) -> dict:
    """Convert an offered QoS profile to the rosbag2 version 9 mapping (TopicInfo form)."""
    return {
        'history': HistoryPolicy(profile.history).name.lower(),
        'depth': int(profile.depth),
        'reliability': ReliabilityPolicy(profile.reliability).name.lower(),
        'durability': DurabilityPolicy(profile.durability).name.lower(),
        'deadline': _duration_dict(profile.deadline),
        'lifespan': _duration_dict(profile.lifespan),
        'liveliness': LivelinessPolicy(profile.liveliness).name.lower(),
        'liveliness_lease_duration': _duration_dict(profile.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(profile.avoid_ros_namespace_conventions),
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


class RecorderNode(Node):
    """Record the bacal graph into a rosbag2 directory."""

    def __init__(self) -> None:
        super().__init__('bacal_recorder')
        settings = self._declare_parameters()
        self.prefixes = settings['topics']
        self.depth = settings['queue_depth']
        self.stop_grace_s = settings['stop_grace_s']
        self.writer = self._open_writer(settings)
        self.subscriptions_by_topic: dict[str, Any] = {}
        self.types: dict[str, str] = {}
        self.known_qos: dict[str, dict] = {}
        self.registered: set[str] = set()
        self.skipped: dict[str, str] = {}
        self.pending: list[tuple[str, bytes]] = []
        self.dropped_pending = 0
        self.flushes = 0
        self.closed = False
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS)
        self._start_timers(settings['discovery_period_s'], settings['flush_period_s'])
        self.get_logger().info(f'recording {", ".join(self.prefixes)} into '
                               f'{self.writer.directory}')
        self.subscribe_known()
        self.discover()

    def _declare_parameters(self) -> dict[str, Any]:
        """Declare every parameter; return the checked values by name."""
        settings = params.declare(self, PARAMETERS)
        settings['topics'] = selection.check_topics(settings['topics'])
        return settings

    def _open_writer(self, settings: dict[str, Any]) -> BagWriter:
        """Create the recording, its metadata taken from the parameters and the command line."""
        now = datetime.datetime.now().astimezone()
        custom = selection.run_metadata(settings['stand_params_file'], settings['scenario'],
                                        sys.argv, now)
        writer = BagWriter(settings['output_dir'] or selection.default_output(now),
                           chunk_size=settings['chunk_size_bytes'], custom_data=custom,
                           library=f'bacal-recorder {custom["software_version"]}',
                           resume=settings['resume'])
        if writer.earlier:
            self.get_logger().warning(
                f'continuing the unfinished recording {writer.directory} with '
                f'{writer.file_name} after {len(writer.earlier)} file(s) holding '
                f'{sum(f.message_count for f in writer.earlier)} messages')
        return writer

    def _start_timers(self, discovery_period_s: float, flush_period_s: float) -> None:
        """Discovery, flush and diagnostics run on wall time (sim time may stand still)."""
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(discovery_period_s, self.discover, clock=wall)
        self.create_timer(flush_period_s, self.flush, clock=wall)
        self.create_timer(1.0, self.publish_diagnostics, clock=wall)

    def subscribe_known(self) -> None:
        """Subscribe to the known topics now, with the QoS their publishers offer."""
        for name, (type_name, kind) in selection.known_topics(self.prefixes).items():
            profile = KNOWN_QOS[kind]
            try:
                self._subscribe(name, type_name, profile.reliability, profile.durability)
            except ValueError as exc:
                self._skip(name, str(exc))
                continue
            self.known_qos[name] = qos_to_dict(profile)
        self.get_logger().info(f'subscribed from the start: {", ".join(self.known_qos)}')

    def discover(self) -> None:
        """Subscribe to every new wanted topic that has a publisher; register it."""
        for name, types in self.get_topic_names_and_types():
            if name in self.registered or not selection.wanted(name, self.prefixes):
                continue
            known = name in self.known_qos
            if not known and len(types) != 1:
                self._skip(name, f'published with several types {types}; not recorded')
                continue
            publishers = [p for p in self.get_publishers_info_by_topic(name)
                          if p.node_name != self.get_name()
                          or p.node_namespace != self.get_namespace()]
            if not publishers:
                continue
            type_name = self.types[name] if known else types[0]
            offered = [qos_to_dict(p.qos_profile) for p in publishers]
            try:
                if not known:
                    message_class(type_name)
                self._register(name, type_name, offered)
            except ValueError as exc:
                self._skip(name, str(exc))
                continue
            if not known:
                profile = matching_qos(offered, self.depth)
                self._subscribe(name, type_name, profile.reliability, profile.durability)

    def _subscribe(self, name: str, type_name: str, reliability: ReliabilityPolicy,
                   durability: DurabilityPolicy) -> None:
        """Subscribe raw to ``name``, ``queue_depth`` deep; ValueError for an unknown type."""
        cls = message_class(type_name)
        profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.depth,
                             reliability=reliability, durability=durability)
        self.subscriptions_by_topic[name] = self.create_subscription(
            cls, name, functools.partial(self.on_message, name), profile, raw=True)
        self.types[name] = type_name

    def _register(self, name: str, type_name: str, offered: list[dict]) -> None:
        """Add ``name`` to the recording with the publishers' QoS (ValueError from the writer)."""
        self.writer.add_topic(name, type_name, offered)
        self.registered.add(name)
        self.get_logger().info(f'recording {name} ({type_name}, {offered[0]["durability"]})')

    def _skip(self, name: str, reason: str) -> None:
        if self.skipped.get(name) != reason:
            self.skipped[name] = reason
            self.get_logger().warning(f'{name}: {reason}')

    def on_message(self, topic: str, data: bytes) -> None:
        """Write one received message, stamped with the node clock (sim time when used)."""
        if topic not in self.registered:
            # a known topic whose first message came before discovery saw its publisher
            try:
                self._register(topic, self.types[topic], [self.known_qos[topic]])
            except ValueError as exc:
                self._skip(topic, str(exc))
                return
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
        if self.writer.failed is not None:
            return
        try:
            if self.pending:
                for held_topic, held in self.pending:
                    self.writer.write(held_topic, now, held)
                self.pending.clear()
            self.writer.write(topic, now, data)
        except BagWriteError as exc:
            self._failed(exc)

    def flush(self) -> None:
        """Close the open chunk (time-based flush)."""
        if not self.closed and self.writer.failed is None:
            try:
                self.writer.flush()
            except BagWriteError as exc:
                self._failed(exc)
                return
            self.flushes += 1

    def _failed(self, exc: BagWriteError) -> None:
        self.get_logger().error(f'{exc}; the recorder stops')

    def exit_status(self) -> int:
        """Return 0, or `DISK_FULL_EXIT` with its one stderr line when a write was refused."""
        if self.writer.failed is None:
            return 0
        print(f'recorder: {self.writer.failed}', file=sys.stderr, flush=True)
        return DISK_FULL_EXIT

    def publish_diagnostics(self) -> None:
        if not rclpy.ok():
            return
        level = diagnostics.WARN if self.skipped or self.dropped_pending else diagnostics.OK
        message = f'{len(self.skipped)} topics not recorded' if self.skipped else 'recording'
        self.diag_pub.publish(diagnostics.array(self, diagnostics.status(
            'bacal_recorder', level, message,
            {'topics': len(self.subscriptions_by_topic), 'messages': self.writer.message_count,
             'flushes': self.flushes, 'dropped_before_clock': self.dropped_pending},
            hardware_id=str(self.writer.directory))))

    def stop(self) -> None:
        """Record on until the data publishers have left (`linger`), then `close`."""
        if self.writer.failed is None:
            linger(self, self.stop_grace_s)
        self.close()

    def close(self) -> None:
        """Finish the recording (summary, footer, metadata.yaml)."""
        if self.closed:
            return
        self.closed = True
        if self.pending and self.writer.failed is None:
            try:
                for topic, data in self.pending:
                    self.writer.write(topic, 0, data)
            except BagWriteError as exc:
                self._failed(exc)
            self.pending.clear()
        self.writer.close()
        if self.writer.failed is not None:
            return
        counts = ', '.join(f'{t.name}: {t.message_count}' for t in self.writer.topics.values())
        print(f'[{self.get_name()}] recording finished in {self.writer.directory}: '
              f'{self.writer.message_count} messages ({counts or "none"})', file=sys.stderr,
              flush=True)


def main(args: list[str] | None = None) -> int:
    return ros_main.run_node('recorder', RecorderNode, args, errors=(ValueError, BagError),
                             close=RecorderNode.stop,
                             done=lambda node: node.writer.failed is not None,
                             status=RecorderNode.exit_status)


if __name__ == '__main__':
    sys.exit(main())
