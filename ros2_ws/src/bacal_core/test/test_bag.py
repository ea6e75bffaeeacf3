"""Tests of the bag module: rosbag2/MCAP writing as rosbag2 does, reading from any writer."""

import math
from pathlib import Path
import shutil
import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import breakup_chunk, StreamReader
from mcap.writer import CompressionType, Writer
import pytest
from rclpy.serialization import serialize_message
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.interfaces import QosTime
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.serde import SerdeError
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import UInt8
import yaml

from bacal_core.recording import bag

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bag_checks import LATCHED, TYPESTORE, VOLATILE  # noqa: E402, I100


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
    writer = bag.BagWriter(directory, chunk_size=4096,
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


@pytest.fixture(scope='module')
def recording(tmp_path_factory) -> tuple[Path, list[tuple]]:
    directory = tmp_path_factory.mktemp('rec') / 'run'
    return directory, write_recording(directory)


def test_round_trip_decodes_every_message_in_order(recording):
    directory, written = recording
    with bag.Bag(directory) as b:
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
    raws = list(bag.Bag(directory).raw_messages(['/bacal/run/face']))
    ref = [(t, ts, data) for t, ts, _, data in written if t == '/bacal/run/face']
    assert [(r.topic, r.log_time_ns, r.data) for r in raws] == ref
    assert {r.type_name for r in raws} == {'std_msgs/msg/UInt8'}


def test_every_message_decodes_with_rosbags(recording):
    directory, written = recording
    with RosbagsReader(directory) as reader:
        decoded = [(c.topic, t, TYPESTORE.deserialize_cdr(raw, c.msgtype))
                   for c, t, raw in reader.messages()]
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    assert len(decoded) == len(written)
    assert qos['/bacal/run/face'][0].durability == QosDurability.TRANSIENT_LOCAL
    assert qos['/bacal/turntable/angle'][0].durability == QosDurability.VOLATILE


def test_every_message_reads_with_mcap_crc_validation(recording):
    directory, written = recording
    with open(directory / f'{directory.name}_0.mcap', 'rb') as f:
        reader = make_reader(f, validate_crcs=True)
        header = reader.get_header()
        summary = reader.get_summary()
        messages = list(reader.iter_messages())
    assert header.profile == 'ros2'
    assert len(messages) == len(written)
    assert summary.statistics.chunk_count > 5
    assert all(c.compression == 'zstd' for c in summary.chunk_indexes)
    for schema, channel, _ in messages:
        assert schema.encoding == 'ros2msg'
        assert channel.message_encoding == 'cdr'
        qos = yaml.safe_load(channel.metadata['offered_qos_profiles'])
        assert qos[0]['reliability'] == 'reliable'


def test_metadata_yaml_is_rosbag2_version_9(recording):
    directory, written = recording
    info = yaml.safe_load((directory / 'metadata.yaml').read_text())
    info = info['rosbag2_bagfile_information']
    assert list(info) == ['version', 'storage_identifier', 'duration', 'starting_time',
                          'message_count', 'topics_with_message_count', 'compression_format',
                          'compression_mode', 'relative_file_paths', 'files', 'custom_data',
                          'ros_distro']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy'
    assert info['message_count'] == len(written)
    times = [w[1] for w in written]
    assert info['starting_time']['nanoseconds_since_epoch'] == min(times)
    assert info['duration']['nanoseconds'] == max(times) - min(times)
    assert info['relative_file_paths'] == [f'{directory.name}_0.mcap']
    assert info['files'][0]['message_count'] == len(written)
    assert info['custom_data'] == {'software_version': 'test-1', 'scenario': 'unit'}
    counts = {e['topic_metadata']['name']: e['message_count']
              for e in info['topics_with_message_count']}
    assert counts == {t: sum(1 for w in written if w[0] == t) for t in counts}
    face = next(e['topic_metadata'] for e in info['topics_with_message_count']
                if e['topic_metadata']['name'] == '/bacal/run/face')
    assert face['type'] == 'std_msgs/msg/UInt8'
    assert face['serialization_format'] == 'cdr'
    assert face['offered_qos_profiles'] == [LATCHED]
    assert face['type_description_hash'] == bag.type_description_hash('std_msgs/msg/UInt8')
    assert face['type_description_hash'].startswith('RIHS01_')


def test_bag_exposes_topics_and_recorded_metadata(recording):
    directory, _ = recording
    with bag.Bag(directory) as b:
        assert b.metadata == {'software_version': 'test-1', 'scenario': 'unit'}
        assert b.mcap_metadata['bacal'] == b.metadata
        embedded = yaml.safe_load(b.mcap_metadata['rosbag2']['serialized_metadata'])
        assert embedded == b.info
        assert b.mcap_metadata['rosbag2']['ROS_DISTRO'] == 'jazzy'
        assert b.topics['/bacal/run/face'].transient_local
        assert not b.topics['/bacal/turntable/angle'].transient_local
        assert b.topics['/bacal/accel/specific_force'].type_name == 'sensor_msgs/msg/Imu'
        bare = bag.Bag(b.files[0])
        assert bare.topics == b.topics
        assert bare.metadata == b.metadata


def test_schema_text_is_built_like_rosbag2():
    text = bag.message_definition('diagnostic_msgs/msg/DiagnosticArray')
    parts = text.split('\n' + bag.SEPARATOR)
    assert [p.split('\n', 1)[0] for p in parts[1:]] == [
        'MSG: diagnostic_msgs/DiagnosticStatus', 'MSG: diagnostic_msgs/KeyValue',
        'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    share = Path(bag._interface_file('diagnostic_msgs/msg/DiagnosticArray', '.msg')).parent
    assert parts[0] == (share / 'DiagnosticArray.msg').read_text()
    assert parts[2].split('\n', 1)[1] == (share / 'KeyValue.msg').read_text()


def test_unknown_types_are_named():
    with pytest.raises(ValueError, match="'no_such_msgs/msg/Thing'.*not installed"):
        bag.message_definition('no_such_msgs/msg/Thing')
    with pytest.raises(ValueError, match="'std_msgs/msg/NoSuch'.*NoSuch.msg"):
        bag.message_definition('std_msgs/msg/NoSuch')
    with pytest.raises(ValueError, match="'JointState' is not pkg/msg/Type"):
        bag.type_description_hash('JointState')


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
    with bag.Bag(directory) as b:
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
    assert len(bag.read_messages(mcap_file)) == 55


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
            'std_msgs/msg/UInt8', 'ros2msg', bag.message_definition('std_msgs/msg/UInt8').encode())
        channel = writer.register_channel('/bacal/run/face', 'cdr', schema,
                                          {'offered_qos_profiles': bag.qos_yaml([LATCHED])})
        for t in times:
            writer.add_message(channel, t, serialize_message(UInt8(data=t)), t)
        writer.finish()
    with bag.Bag(path) as b:
        got = list(b.messages())
        assert b.topics['/bacal/run/face'].transient_local
        assert b.warnings == []
    assert [(t, m.data) for _, t, m in got] == [(t, t) for t in sorted(times)]
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(path.read_bytes()[:-40])
    with bag.Bag(cut) as b:
        assert [m.data for _, _, m in b.messages()] == sorted(times)
        assert len(b.warnings) == 1


def test_chunks_out_of_time_order_come_back_sorted(tmp_path):
    writer = bag.BagWriter(tmp_path / 'shuffled', chunk_size=1024)
    writer.add_topic('/x', 'std_msgs/msg/UInt8', [VOLATILE])
    times = [50, 10, 40, 20, 30, 5, 45, 15]
    for t in times:
        writer.write('/x', t, serialize_message(UInt8(data=t)))
        writer.flush()
    writer.close()
    got = bag.read_messages(tmp_path / 'shuffled')
    assert [t for _, t, _ in got] == sorted(times)
    assert [m.data for _, _, m in got] == sorted(times)


def test_directory_of_several_files_without_metadata_merges_by_time(tmp_path):
    parts = []
    for k in range(2):
        writer = bag.BagWriter(tmp_path / f'part{k}', chunk_size=1024)
        writer.add_topic('/x', 'std_msgs/msg/UInt8', [VOLATILE])
        for i in range(k, 20, 2):
            writer.write('/x', i, serialize_message(UInt8(data=i)))
        writer.close()
        parts.append(tmp_path / f'part{k}' / f'part{k}_0.mcap')
    merged = tmp_path / 'merged'
    merged.mkdir()
    for p in parts:
        shutil.copy(p, merged / p.name)
    with bag.Bag(merged) as b:
        assert b.info is None
        assert [m.data for _, _, m in b.messages()] == list(range(20))
        assert b.topics['/x'].message_count == 20


def chunk_layout(path: Path) -> list[tuple[int, int]]:
    """Return (end offset, message count) of each chunk of a complete MCAP file."""
    out = []
    with open(path, 'rb') as f:
        for index in make_reader(f).get_summary().chunk_indexes:
            f.seek(index.chunk_start_offset)
            chunk = next(StreamReader(f, skip_magic=True, emit_chunks=True).records)
            n = sum(isinstance(r, Message) for r in breakup_chunk(chunk))
            out.append((index.chunk_start_offset + index.chunk_length, n))
    return out


def test_truncated_file_reads_every_complete_chunk(recording, tmp_path):
    directory, written = recording
    source = directory / f'{directory.name}_0.mcap'
    data = source.read_bytes()
    layout = chunk_layout(source)
    assert sum(n for _, n in layout) == len(written)
    assert len({n for _, n in layout}) >= 1 and len(layout) > 5
    cut_file = tmp_path / 'cut.mcap'
    offsets = sorted(set(list(range(0, 64)) + list(range(64, len(data), 97))
                         + [e - 1 for e, _ in layout] + [e for e, _ in layout]))
    boundaries = {e for e, _ in layout}
    for cut in offsets:
        cut_file.write_bytes(data[:cut])
        with bag.Bag(cut_file) as b:
            got = [(r.topic, r.log_time_ns, r.data) for r in b.raw_messages()]
            if cut in boundaries:
                assert len(list(b.messages())) == len(got)
            warnings = list(b.warnings)
            lost = b.lost_bytes
        expected = sum(n for end, n in layout if end <= cut)
        assert len(got) == expected, f'cut at byte {cut}'
        assert got == [(t, ts, d) for t, ts, _, d in written[:expected]]
        assert len(warnings) == 1, f'cut at byte {cut}: {warnings}'
        assert f'of {cut} ' in warnings[0] or 'inside the MCAP magic' in warnings[0]
        assert 0 <= lost <= cut


def test_truncated_file_warning_counts_the_loss(recording, tmp_path):
    directory, written = recording
    data = (directory / f'{directory.name}_0.mcap').read_bytes()
    cut = tmp_path / 'dead.mcap'
    cut.write_bytes(data[:len(data) // 2])
    with bag.Bag(cut) as b:
        n = len(list(b.messages()))
        assert 0 < n < len(written)
        assert b.lost_bytes > 0
        assert f'lost {b.lost_bytes} bytes' in b.warnings[0]
        assert b.metadata['software_version'] == 'test-1'
        assert '/bacal/run/face' in b.topics


@pytest.mark.parametrize('which', [0, 3])
def test_corrupt_chunk_is_skipped_with_a_warning(tmp_path, which):
    directory = tmp_path / 'rec'
    written = write_recording(directory, n=100, flush_every=10)
    path = directory / f'{directory.name}_0.mcap'
    layout = chunk_layout(path)
    data = bytearray(path.read_bytes())
    end, count = layout[which]
    data[end - 10] ^= 0xFF
    path.write_bytes(bytes(data))
    with bag.Bag(path) as b:
        got = list(b.messages())
        assert len(got) == len(written) - count
        assert len(b.warnings) == 1
        assert 'corrupt chunk' in b.warnings[0]


def test_garbage_file_is_a_bag_format_error(tmp_path):
    garbage = tmp_path / 'garbage.mcap'
    garbage.write_bytes(b'SQLite format 3\x00' + bytes(100))
    with pytest.raises(bag.BagFormatError, match=r'garbage\.mcap: not an MCAP file'):
        bag.Bag(garbage)


def test_missing_path_is_a_bag_not_found_error(tmp_path):
    with pytest.raises(bag.BagNotFoundError, match=r'nowhere: no such file or directory'):
        bag.Bag(tmp_path / 'nowhere')


def test_empty_directory_is_a_bag_not_found_error(tmp_path):
    with pytest.raises(bag.BagNotFoundError, match='neither metadata.yaml nor any .mcap'):
        bag.Bag(tmp_path)


def test_unparsable_metadata_is_a_bag_format_error(tmp_path):
    (tmp_path / 'metadata.yaml').write_text('rosbag2_bagfile_information: [unclosed\n')
    with pytest.raises(bag.BagFormatError, match=r'metadata\.yaml: not valid YAML'):
        bag.Bag(tmp_path)


def test_sqlite3_recording_is_a_bag_format_error(tmp_path):
    (tmp_path / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: sqlite3\n')
    with pytest.raises(bag.BagFormatError, match="storage_identifier 'sqlite3' is not"):
        bag.Bag(tmp_path)


def test_metadata_listing_a_missing_file_is_named(recording, tmp_path):
    directory, _ = recording
    copy = tmp_path / 'copy'
    copy.mkdir()
    shutil.copy(directory / 'metadata.yaml', copy / 'metadata.yaml')
    with pytest.raises(bag.BagNotFoundError, match=f'lists missing files: .*{directory.name}'):
        bag.Bag(copy)


def test_undecodable_message_is_a_bag_decode_error(tmp_path):
    writer = bag.BagWriter(tmp_path / 'bad', chunk_size=1024)
    writer.add_topic('/bacal/accel/specific_force', 'sensor_msgs/msg/Imu', [VOLATILE])
    writer.write('/bacal/accel/specific_force', 7, b'\x00\x01\x00\x00\x01\x02')
    writer.close()
    with pytest.raises(bag.BagDecodeError,
                       match=r'topic /bacal/accel/specific_force \(sensor_msgs/msg/Imu\) '
                             r'message at log time 7 ns does not decode'):
        bag.read_messages(tmp_path / 'bad')


def test_writer_refuses_to_overwrite_and_bad_arguments(tmp_path):
    (tmp_path / 'exists').mkdir()
    with pytest.raises(bag.BagError, match='exists already'):
        bag.BagWriter(tmp_path / 'exists')
    with pytest.raises(ValueError, match='chunk_size must be at least 1024 bytes, got 10'):
        bag.BagWriter(tmp_path / 'small', chunk_size=10)
    writer = bag.BagWriter(tmp_path / 'w')
    with pytest.raises(ValueError, match="topic '/x' is not registered"):
        writer.write('/x', 0, b'')
    writer.add_topic('/x', 'std_msgs/msg/UInt8')
    with pytest.raises(ValueError, match="topic '/x' is registered already"):
        writer.add_topic('/x', 'std_msgs/msg/UInt8')
    with pytest.raises(ValueError, match='log_time_ns must be >= 0, got -1'):
        writer.write('/x', -1, b'')
    writer.close()


@pytest.mark.parametrize('position,velocity,effort,rosbags_ok', [
    ([0.5], [0.0], [], False),
    ([0.5], [], [], False),
    ([0.5], [], [1.0], False),
    ([0.5], [0.0], [math.nan], True),
    ([0.5], [0.0], [0.0], True),
])
def test_fast_cdr_empty_float64_sequence_pitfall(position, velocity, effort, rosbags_ok):
    """Pin which JointState shapes the rosbags reader rejects (ARCHITECTURE.md 4.4).

    ``rclpy.serialization.serialize_message`` (Fast-CDR) aligns an empty float64[] to 8 bytes
    after its length; rosbags does not, so its size check fails. The same messages as received
    from the wire are not padded and decode (test_recorder records that shape); only bags
    written from ``serialize_message`` output need the one-element shapes.
    """
    data = serialize_message(JointState(name=['turntable'], position=position,
                                        velocity=velocity, effort=effort))
    if rosbags_ok:
        decoded = TYPESTORE.deserialize_cdr(data, 'sensor_msgs/msg/JointState')
        assert list(decoded.position) == position
    else:
        with pytest.raises(SerdeError, match='CDR message size mismatch'):
            TYPESTORE.deserialize_cdr(data, 'sensor_msgs/msg/JointState')
