"""Recording helpers shared by the recording, recorder and system recording tests.

Imported by path (``sys.path``), as ``run_streams`` is: the package tests and ``tests/`` both
use it, and pytest's importlib mode puts no test directory on the path by itself.
"""

import math
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from mcap.reader import make_reader
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import get_typestore, Stores
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import UInt8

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
