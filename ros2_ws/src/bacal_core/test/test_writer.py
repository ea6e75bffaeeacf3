"""Tests of the writer: rosbag2/MCAP written as rosbag2 does, open with outside readers."""

import math
from pathlib import Path
import sys

from mcap.reader import make_reader
import pytest
from rclpy.serialization import serialize_message
from rosbags.interfaces import QosDurability
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.serde import SerdeError
from sensor_msgs.msg import JointState
from std_msgs.msg import UInt8
import yaml

from bacal_core.recording.errors import BagError
from bacal_core.recording.reader import Bag
from bacal_core.recording.schema import type_description_hash
from bacal_core.recording.writer import BagWriteError, BagWriter

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bag_checks import LATCHED, TYPESTORE, write_recording  # noqa: E402, I100


@pytest.fixture(scope='module')
def recording(tmp_path_factory) -> tuple[Path, list[tuple]]:
    directory = tmp_path_factory.mktemp('rec') / 'run'
    return directory, write_recording(directory)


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
    assert face['type_description_hash'] == type_description_hash('std_msgs/msg/UInt8')
    assert face['type_description_hash'].startswith('RIHS01_')


def test_writer_refuses_to_overwrite_and_bad_arguments(tmp_path):
    (tmp_path / 'exists').mkdir()
    with pytest.raises(BagError, match='exists already'):
        BagWriter(tmp_path / 'exists')
    with pytest.raises(ValueError, match='chunk_size must be at least 1024 bytes, got 10'):
        BagWriter(tmp_path / 'small', chunk_size=10)
    writer = BagWriter(tmp_path / 'w')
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
    """Pin which JointState shapes the rosbags reader rejects (docs/interface.md §4).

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


def test_resume_adds_the_next_file_and_metadata_covers_every_file(tmp_path):
    directory = tmp_path / 'rec'
    first = BagWriter(directory, chunk_size=1024, custom_data={'started_utc': 'first'})
    first.add_topic('/bacal/run/face', 'std_msgs/msg/UInt8', [LATCHED])
    for i in range(40):
        first.write('/bacal/run/face', 1000 + i, serialize_message(UInt8(data=1)))
    first.flush()
    first.write('/bacal/run/face', 2000, serialize_message(UInt8(data=1)))  # never flushed
    # the writer is killed hard: no footer, no metadata.yaml; the unflushed message is lost
    first._stream.flush()
    with pytest.raises(BagError, match='exists already'):
        BagWriter(directory)
    second = BagWriter(directory, custom_data={'started_utc': 'second'}, resume=True)
    assert second.file_name == 'rec_1.mcap'
    second.add_topic('/bacal/run/face', 'std_msgs/msg/UInt8', [LATCHED])
    for i in range(5):
        second.write('/bacal/run/face', 5000 + i, serialize_message(UInt8(data=2)))
    second.close()
    info = yaml.safe_load((directory / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['relative_file_paths'] == ['rec_0.mcap', 'rec_1.mcap']
    assert [f['message_count'] for f in info['files']] == [40, 5]
    assert info['message_count'] == 45
    assert info['starting_time']['nanoseconds_since_epoch'] == 1000
    assert info['duration']['nanoseconds'] == 5004 - 1000
    assert info['custom_data'] == {'started_utc': 'first', 'recorder_restarts': '1'}
    with Bag(directory) as bag:
        faces = [m.data for _, _, m in bag.messages()]
        assert bag.topics['/bacal/run/face'].message_count == 45
        assert any('ends without a footer' in w for w in bag.warnings), bag.warnings
    assert faces == [1] * 40 + [2] * 5
    with pytest.raises(BagError, match='finished recording'):
        BagWriter(directory, resume=True)


def test_resume_refuses_a_folder_that_is_not_the_recordings(tmp_path):
    (tmp_path / 'rec').mkdir()
    (tmp_path / 'rec' / 'notes.txt').write_text('x')
    with pytest.raises(BagError, match=r'notes.txt: is not a file of the recording'):
        BagWriter(tmp_path / 'rec', resume=True)


def test_a_full_file_system_fails_the_writer_naming_the_file_and_the_space(tmp_path):
    import resource
    import signal

    directory = tmp_path / 'rec'
    writer = BagWriter(directory, chunk_size=1024)
    writer.add_topic('/bacal/run/face', 'std_msgs/msg/UInt8', [LATCHED])
    for i in range(20):
        writer.write('/bacal/run/face', 1000 + i, serialize_message(UInt8(data=1)))
    writer.flush()
    kept = (directory / 'rec_0.mcap').stat().st_size
    previous = resource.getrlimit(resource.RLIMIT_FSIZE)
    handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (kept + 100, previous[1]))
    try:
        with pytest.raises(BagWriteError, match=r'rec_0.mcap: no room left \(File too large; '
                           r'\d+ bytes free on its file system\); the recording is kept up to '
                           'its last flushed chunk'):
            for i in range(2000):
                writer.write('/bacal/run/face', 2000 + i, serialize_message(UInt8(data=2)))
        with pytest.raises(BagWriteError):
            writer.flush()
        writer.close()
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, previous)
        signal.signal(signal.SIGXFSZ, handler)
    assert writer.failed is not None and not (directory / 'metadata.yaml').exists()
    with Bag(directory) as bag:
        faces = [m.data for _, _, m in bag.messages()]
    assert faces[:20] == [1] * 20 and set(faces[20:]) <= {2}
