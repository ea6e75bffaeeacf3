"""Recording helpers shared by the recording, replay, info, recorder and system recording tests.

``write_bag`` writes a run as bacal's recorder does; ``write_rosbags`` writes the same messages
as ``ros2 bag record`` would (the ``rosbags`` writer: rosbag2's metadata.yaml, MCAP or sqlite3,
no bacal metadata) and ``split`` joins such recordings into one split recording.

Imported by path (``sys.path``), as ``run_streams`` is: the package tests and ``tests/`` both use
it, and pytest's importlib mode puts no test directory on the path by itself.
"""

import math
from pathlib import Path
import shutil
from typing import Any, Callable, Iterable

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from mcap.reader import make_reader
from rclpy.serialization import serialize_message
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.interfaces import QosTime
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.typesys import get_typestore, Stores
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String, UInt8
import yaml

from bacal_core.recording.metadata import INFINITE_DURATION
from bacal_core.recording.writer import BagWriter

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
#: Offered QoS of a latched topic (face, result) in the rosbag2 metadata form.
LATCHED = {'history': 'keep_last', 'depth': 1, 'reliability': 'reliable',
           'durability': 'transient_local', 'deadline': INFINITE_DURATION,
           'lifespan': INFINITE_DURATION, 'liveliness': 'automatic',
           'liveliness_lease_duration': INFINITE_DURATION,
           'avoid_ros_namespace_conventions': False}
#: Offered QoS of a data topic (angles, windows, diagnostics), depth 10.
VOLATILE = dict(LATCHED, depth=10, durability='volatile')


def check_with_outside_readers(directory: Path) -> dict[str, int]:
    """Decode every message with rosbags and read every one with MCAP CRC validation.

    Returns the message count per topic; fails when the two readers count differently.
    """
    counts: dict[str, int] = {}
    with RosbagsReader(directory) as reader:
        for connection, _, raw in reader.messages():
            TYPESTORE.deserialize_cdr(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    n = 0
    for path in directory.glob('*.mcap'):
        with open(path, 'rb') as f:
            n += sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages())
    assert n == sum(counts.values())
    return counts


def angle_msg(i: int) -> JointState:
    msg = JointState(name=['turntable'], position=[0.001 * i], velocity=[0.0],
                     effort=[math.nan])
    msg.header.stamp.sec = 100 + i // 100
    msg.header.stamp.nanosec = (i % 100) * 10_000_000
    return msg


def imu_msg(i: int) -> Imu:
    msg = Imu()
    msg.header.frame_id = 'block'
    msg.linear_acceleration.x = 1e-3 * i
    msg.linear_acceleration.z = 9.80665
    msg.linear_acceleration_covariance = [1e-10 * (k + 1) for k in range(9)]
    msg.orientation_covariance[0] = -1.0
    msg.angular_velocity_covariance[0] = -1.0
    return msg


def write_recording(directory: Path, n: int = 300, flush_every: int = 25) -> list[tuple]:
    """Write a small run (angles, accel windows, face, diagnostics).

    Returns (topic, log time, message, CDR bytes) per message: Fast-CDR leaves its alignment
    padding uninitialised, so re-serialising a message need not give the same bytes.
    """
    written = []
    writer = BagWriter(directory, chunk_size=4096,
                       custom_data={'software_version': 'test-1', 'scenario': 'unit'})
    writer.add_topic('/bacal/turntable/angle', 'sensor_msgs/msg/JointState', [VOLATILE])
    writer.add_topic('/bacal/accel/specific_force', 'sensor_msgs/msg/Imu', [VOLATILE])
    writer.add_topic('/bacal/run/face', 'std_msgs/msg/UInt8', [LATCHED])
    writer.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', [VOLATILE])
    for i in range(n):
        t = 10**18 + i * 10_000_000
        items = [('/bacal/turntable/angle', angle_msg(i))]
        if i % 10 == 0:
            items.append(('/bacal/accel/specific_force', imu_msg(i)))
        if i % 100 == 0:
            items.append(('/bacal/run/face', UInt8(data=1 + (i // 100) % 2)))
            diag = DiagnosticArray(status=[DiagnosticStatus(
                name='accel', message='ok', values=[KeyValue(key='frames', value=str(i))])])
            items.append(('/diagnostics', diag))
        for topic, msg in items:
            data = serialize_message(msg)
            writer.write(topic, t, data)
            written.append((topic, t, msg, data))
        if i % flush_every == flush_every - 1:
            writer.flush()
    writer.close()
    return written


#: The topics of a run written by ``write_bag``, with their types.
RUN_TOPICS = {'/bacal/turntable/angle': 'sensor_msgs/msg/JointState',
              '/bacal/accel/specific_force': 'sensor_msgs/msg/Imu',
              '/bacal/run/face': 'std_msgs/msg/UInt8',
              '/bacal/estimator/run_inputs': 'std_msgs/msg/String'}
NS = 1_000_000_000
#: Stand parameters of the ``run_streams`` synthetic run.
STAND = {'delta_arcsec': 25.0, 'g_local_mps2': 9.8192, 'level_arcsec': [0.0, 0.0],
         'settle_s': 1.0, 'dwell_s': 4.0, 'min_windows': 4, 'min_coverage': 0.75,
         'plan_step_deg': 45.0, 'max_angle_gap_s': 1.0, 'reorder_horizon_s': 0.5}


def stamp(t_ns: int) -> Time:
    sec, nanosec = divmod(t_ns, NS)
    return Time(sec=sec, nanosec=nanosec)


def run_items(events: Iterable[tuple], run_inputs: Iterable[tuple] = (),
              frame_id: str | Callable[[int], str] = '') -> list[tuple]:
    """Return the messages of ``run_streams`` events as (log time, topic, message), in order.

    Table and accelerometer messages are logged 1 ms after their stamp; ``run_inputs`` are
    (log time, entry dict) of ``/bacal/estimator/run_inputs``; ``frame_id`` is the windows'
    ``header.frame_id``, or a function of their stamp [ns] that returns it.
    """
    out = []
    for kind, t, *payload in events:
        if kind == 'angle':
            msg = JointState(name=['turntable'], position=[payload[0]], velocity=[payload[1]])
            msg.header.stamp = stamp(t)
            out.append((t + 1_000_000, '/bacal/turntable/angle', msg))
        elif kind == 'accel':
            msg = Imu()
            msg.header.stamp = stamp(t)
            msg.header.frame_id = frame_id(t) if callable(frame_id) else frame_id
            y = payload[0]
            msg.linear_acceleration.x, msg.linear_acceleration.y = y[0], y[1]
            msg.linear_acceleration.z = y[2]
            msg.linear_acceleration_covariance = [float(v) for v in payload[1].ravel()]
            out.append((t + 1_000_000, '/bacal/accel/specific_force', msg))
        else:
            out.append((t, '/bacal/run/face', UInt8(data=payload[0])))
    for t, entry in run_inputs:
        out.append((t, '/bacal/estimator/run_inputs', String(data=yaml.safe_dump(entry))))
    return sorted(out, key=lambda e: e[0])


def write_bag(path: Path, events: Iterable[tuple], run_inputs: Iterable[tuple] = (),
              stand_text: str | None = None,
              frame_id: str | Callable[[int], str] = '') -> Path:
    """Write a run's events as bacal's recorder does (``stand_text`` stored when given).

    ``frame_id``: the windows' ``header.frame_id``, as for `run_items`.
    """
    custom = {'stand_parameters': stand_text} if stand_text else {}
    writer = BagWriter(path, custom_data=custom)
    for name, kind in RUN_TOPICS.items():
        writer.add_topic(name, kind)
    for t, topic, msg in run_items(events, run_inputs, frame_id):
        writer.write(topic, t, serialize_message(msg))
    writer.close()
    return path


def rosbags_qos(profile: dict) -> Qos:
    """Return a rosbag2 QoS mapping (``LATCHED``, ``VOLATILE``) as a rosbags ``Qos``."""
    def duration(d: dict) -> QosTime:
        return QosTime(d['sec'], d['nsec'])
    return Qos(QosHistory[profile['history'].upper()], profile['depth'],
               QosReliability[profile['reliability'].upper()],
               QosDurability[profile['durability'].upper()], duration(profile['deadline']),
               duration(profile['lifespan']), QosLiveliness[profile['liveliness'].upper()],
               duration(profile['liveliness_lease_duration']),
               profile['avoid_ros_namespace_conventions'])


def write_rosbags(path: Path, items: Iterable[tuple], topics: dict[str, Any],
                  storage: str = 'mcap') -> Path:
    """Write (log time, topic, message or CDR bytes) with the rosbags writer, as rosbag2 does.

    ``topics`` maps each topic (written to or not) to its type, or to ``(type, msgdef,
    rihs01)`` for a type the typestore lacks; every topic gets ``LATCHED`` QoS when its name
    ends in ``face``, else ``VOLATILE``. ``storage`` is 'mcap' or 'sqlite3'.
    """
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with RosbagsWriter(path, version=9, storage_plugin=plugin) as writer:
        connections = {}
        for topic, kind in topics.items():
            qos = [rosbags_qos(LATCHED if topic.endswith('face') else VOLATILE)]
            if isinstance(kind, tuple):
                connections[topic] = writer.add_connection(
                    topic, kind[0], msgdef=kind[1], rihs01=kind[2], offered_qos_profiles=qos)
            else:
                connections[topic] = writer.add_connection(
                    topic, kind, typestore=TYPESTORE, offered_qos_profiles=qos)
        for t, topic, msg in items:
            data = msg if isinstance(msg, bytes) else serialize_message(msg)
            writer.write(connections[topic], t, data)
    return path


def split(path: Path, parts: list[Path]) -> Path:
    """Join the one-file recordings ``parts`` into one split recording (files + metadata.yaml)."""
    path.mkdir()
    infos = [yaml.safe_load((p / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
             for p in parts]
    info = dict(infos[0], relative_file_paths=[], files=[])
    counts: dict[str, int] = {}
    for part, part_info in zip(parts, infos):
        for name in part_info['relative_file_paths']:
            shutil.move(str(part / name), str(path / name))
            info['relative_file_paths'].append(name)
        info['files'] += part_info['files']
        for entry in part_info['topics_with_message_count']:
            name = entry['topic_metadata']['name']
            counts[name] = counts.get(name, 0) + entry['message_count']
    for entry in info['topics_with_message_count']:
        entry['message_count'] = counts[entry['topic_metadata']['name']]
    info['message_count'] = sum(counts.values())
    starts = [i['starting_time']['nanoseconds_since_epoch'] for i in infos]
    ends = [s + i['duration']['nanoseconds'] for s, i in zip(starts, infos)]
    info['starting_time'] = {'nanoseconds_since_epoch': min(starts)}
    info['duration'] = {'nanoseconds': max(ends) - min(starts)}
    (path / 'metadata.yaml').write_text(yaml.safe_dump({'rosbag2_bagfile_information': info}))
    return path
