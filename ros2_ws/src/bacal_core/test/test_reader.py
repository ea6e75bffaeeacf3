"""Tests of the reader: bacal's, rosbags' and the mcap library's recordings, in time order."""

from pathlib import Path
import shutil
import sys

from mcap.writer import CompressionType, Writer
import pytest
from rclpy.serialization import serialize_message
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.interfaces import QosTime
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import UInt8
import yaml

from bacal_core.recording.errors import BagDecodeError, BagFormatError, BagNotFoundError
from bacal_core.recording.metadata import qos_yaml
from bacal_core.recording.reader import Bag, read_messages
from bacal_core.recording.schema import message_definition
from bacal_core.recording.writer import BagWriter

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bag_checks import LATCHED, TYPESTORE, VOLATILE, write_recording  # noqa: E402, I100


@pytest.fixture(scope='module')
def recording(tmp_path_factory) -> tuple[Path, list[tuple]]:
    directory = tmp_path_factory.mktemp('rec') / 'run'
    return directory, write_recording(directory)


def test_round_trip_decodes_every_message_in_order(recording):
    directory, written = recording
    with Bag(directory) as b:
        got = list(b.messages())
        assert b.warnings == []
    assert [(t, ts) for t, ts, _ in got] == [w[:2] for w in written]
    for (_, _, msg), (_, _, ref, _) in zip(got, written):
        if isinstance(ref, JointState):
            assert msg.position == list(ref.position)
            assert msg.header.stamp.sec == ref.header.stamp.sec
        elif isinstance(ref, Imu):
            assert msg.linear_acceleration.x == ref.linear_acceleration.x
            assert msg.linear_acceleration_covariance == list(ref.linear_acceleration_covariance)
        elif isinstance(ref, UInt8):
            assert msg.data == ref.data


def test_raw_messages_are_the_cdr_bytes_written(recording):
    directory, written = recording
    raws = list(Bag(directory).raw_messages(['/bacal/run/face']))
    ref = [(t, ts, data) for t, ts, _, data in written if t == '/bacal/run/face']
    assert [(r.topic, r.log_time_ns, r.data) for r in raws] == ref
    assert {r.type_name for r in raws} == {'std_msgs/msg/UInt8'}


def test_bag_exposes_topics_and_recorded_metadata(recording):
    directory, _ = recording
    with Bag(directory) as b:
        assert b.metadata == {'software_version': 'test-1', 'scenario': 'unit'}
        assert b.mcap_metadata['bacal'] == b.metadata
        embedded = yaml.safe_load(b.mcap_metadata['rosbag2']['serialized_metadata'])
        assert embedded == b.info
        assert b.mcap_metadata['rosbag2']['ROS_DISTRO'] == 'jazzy'
        assert b.topics['/bacal/run/face'].transient_local
        assert not b.topics['/bacal/turntable/angle'].transient_local
        assert b.topics['/bacal/accel/specific_force'].type_name == 'sensor_msgs/msg/Imu'
        bare = Bag(b.files[0])
        assert bare.topics == b.topics
        assert bare.metadata == b.metadata


def test_reads_a_recording_of_the_rosbags_writer(tmp_path):
    directory = tmp_path / 'rosbags_rec'
    qos = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
              QosTime(0, 0), QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)
    String_ = TYPESTORE.types['std_msgs/msg/String']
    Float64 = TYPESTORE.types['std_msgs/msg/Float64']
    with RosbagsWriter(directory, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        status = writer.add_connection('/bacal/run/status', 'std_msgs/msg/String',
                                       typestore=TYPESTORE, offered_qos_profiles=[qos])
        target = writer.add_connection('/bacal/turntable/target', 'std_msgs/msg/Float64',
                                       typestore=TYPESTORE)
        for i in range(50):
            writer.write(target, 1000 + 2 * i,
                         TYPESTORE.serialize_cdr(Float64(data=0.5 * i), 'std_msgs/msg/Float64'))
            if i % 10 == 0:
                writer.write(status, 1001 + 2 * i, TYPESTORE.serialize_cdr(
                    String_(data=f'state: {i}'), 'std_msgs/msg/String'))
    with Bag(directory) as b:
        got = list(b.messages())
        assert b.topics['/bacal/run/status'].transient_local
        assert b.topics['/bacal/turntable/target'].message_count == 50
        assert b.warnings == []
    assert len(got) == 55
    assert [t for _, t, _ in got] == sorted(t for _, t, _ in got)
    assert [m.data for topic, _, m in got if topic == '/bacal/turntable/target'] == [
        0.5 * i for i in range(50)]
    assert got[1][2].data == 'state: 0'
    mcap_file = next(directory.glob('*.mcap'))
    assert len(read_messages(mcap_file)) == 55


@pytest.mark.parametrize('chunking,compression', [
    (False, CompressionType.NONE), (True, CompressionType.LZ4), (True, CompressionType.NONE)])
def test_reads_bare_mcap_of_the_mcap_library_writer(tmp_path, chunking, compression):
    """Another writer's layout: unchunked records, lz4 or uncompressed chunks, ros2 profile."""
    path = tmp_path / 'other.mcap'
    times = [30, 10, 20, 40, 5]
    with open(path, 'wb') as f:
        writer = Writer(f, chunk_size=64, compression=compression, use_chunking=chunking)
        writer.start(profile='ros2', library='another-writer')
        schema = writer.register_schema(
            'std_msgs/msg/UInt8', 'ros2msg', message_definition('std_msgs/msg/UInt8').encode())
        channel = writer.register_channel('/bacal/run/face', 'cdr', schema,
                                          {'offered_qos_profiles': qos_yaml([LATCHED])})
        for t in times:
            writer.add_message(channel, t, serialize_message(UInt8(data=t)), t)
        writer.finish()
    with Bag(path) as b:
        got = list(b.messages())
        assert b.topics['/bacal/run/face'].transient_local
        assert b.warnings == []
    assert [(t, m.data) for _, t, m in got] == [(t, t) for t in sorted(times)]
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(path.read_bytes()[:-40])
    with Bag(cut) as b:
        assert [m.data for _, _, m in b.messages()] == sorted(times)
        assert len(b.warnings) == 1


def test_chunks_out_of_time_order_come_back_sorted(tmp_path):
    writer = BagWriter(tmp_path / 'shuffled', chunk_size=1024)
    writer.add_topic('/x', 'std_msgs/msg/UInt8', [VOLATILE])
    times = [50, 10, 40, 20, 30, 5, 45, 15]
    for t in times:
        writer.write('/x', t, serialize_message(UInt8(data=t)))
        writer.flush()
    writer.close()
    got = read_messages(tmp_path / 'shuffled')
    assert [t for _, t, _ in got] == sorted(times)
    assert [m.data for _, _, m in got] == sorted(times)


def test_directory_of_several_files_without_metadata_merges_by_time(tmp_path):
    parts = []
    for k in range(2):
        writer = BagWriter(tmp_path / f'part{k}', chunk_size=1024)
        writer.add_topic('/x', 'std_msgs/msg/UInt8', [VOLATILE])
        for i in range(k, 20, 2):
            writer.write('/x', i, serialize_message(UInt8(data=i)))
        writer.close()
        parts.append(tmp_path / f'part{k}' / f'part{k}_0.mcap')
    merged = tmp_path / 'merged'
    merged.mkdir()
    for p in parts:
        shutil.copy(p, merged / p.name)
    with Bag(merged) as b:
        assert b.info is None
        assert [m.data for _, _, m in b.messages()] == list(range(20))
        assert b.topics['/x'].message_count == 20


def test_garbage_file_is_a_bag_format_error(tmp_path):
    garbage = tmp_path / 'garbage.mcap'
    garbage.write_bytes(b'SQLite format 3\x00' + bytes(100))
    with pytest.raises(BagFormatError, match=r'garbage\.mcap: not an MCAP file'):
        Bag(garbage)


def test_missing_path_is_a_bag_not_found_error(tmp_path):
    with pytest.raises(BagNotFoundError, match=r'nowhere: no such file or directory'):
        Bag(tmp_path / 'nowhere')


def test_empty_directory_is_a_bag_not_found_error(tmp_path):
    with pytest.raises(BagNotFoundError, match='neither metadata.yaml nor any .mcap'):
        Bag(tmp_path)


def test_metadata_listing_a_missing_file_is_named(recording, tmp_path):
    directory, _ = recording
    copy = tmp_path / 'copy'
    copy.mkdir()
    shutil.copy(directory / 'metadata.yaml', copy / 'metadata.yaml')
    with pytest.raises(BagNotFoundError, match=f'lists missing files: .*{directory.name}'):
        Bag(copy)


def test_undecodable_message_is_a_bag_decode_error(tmp_path):
    writer = BagWriter(tmp_path / 'bad', chunk_size=1024)
    writer.add_topic('/bacal/accel/specific_force', 'sensor_msgs/msg/Imu', [VOLATILE])
    writer.write('/bacal/accel/specific_force', 7, b'\x00\x01\x00\x00\x01\x02')
    writer.close()
    with pytest.raises(BagDecodeError,
                       match=r'topic /bacal/accel/specific_force \(sensor_msgs/msg/Imu\) '
                             r'message at log time 7 ns does not decode'):
        read_messages(tmp_path / 'bad')
