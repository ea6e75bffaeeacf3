"""Info CLI: every rosbag2 layout described with the counts written, and failures in one line."""

import json
from pathlib import Path
import sys

import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import UInt8

from bacal_core.recording.reader import Bag
from bacal_core.tools.info import main

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bag_checks import split, write_recording, write_rosbags  # noqa: E402, I100

SERVICE_EVENT = '/bacal_face/set_face/_service_event'
#: What rosbag2 stores as the schema of a service event: the .srv text, not a message.
SRV_TEXT = 'uint8 face\n---\nbool success\nstring message\n'
TOPICS = {'/bacal/turntable/angle': 'sensor_msgs/msg/JointState',
          '/bacal/run/face': 'std_msgs/msg/UInt8',
          '/bacal/run/status': 'std_msgs/msg/String',      # registered, never written
          SERVICE_EVENT: ('bacal_test/srv/SetFace_Event', SRV_TEXT, 'RIHS01_' + '1' * 64),
          '/bacal/broken': ('bacal_test/msg/Broken', 'this is ! no definition',
                            'RIHS01_' + '2' * 64)}
COUNTS = {'/bacal/turntable/angle': 30, '/bacal/run/face': 2, '/bacal/run/status': 0,
          SERVICE_EVENT: 4, '/bacal/broken': 3}
T0 = 1_700_000_000 * 1_000_000_000


def items() -> list[tuple]:
    out = []
    for i in range(30):
        msg = JointState(name=['turntable'], position=[0.01 * i], velocity=[0.0])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(T0 + i * 10**8, 10**9)
        out.append((T0 + i * 10**8, '/bacal/turntable/angle', msg))
    out += [(T0 + 5, '/bacal/run/face', UInt8(data=1)),
            (T0 + 2 * 10**9, '/bacal/run/face', UInt8(data=2))]
    out += [(T0 + k * 10**8 + 7, SERVICE_EVENT, b'\x00\x01\x00\x00' + bytes(8)) for k in range(4)]
    out += [(T0 + k * 10**8 + 9, '/bacal/broken', b'\x00\x01\x00\x00\x05') for k in range(3)]
    return sorted(out, key=lambda e: e[0])


def write_layout(tmp_path: Path, layout: str) -> Path:
    """Write the items in one of the layouts rosbag2 produces; return what to open."""
    storage = 'sqlite3' if 'sqlite3' in layout else 'mcap'
    if layout.startswith('split'):
        rows = items()
        bag = split(tmp_path / 'split', [
            write_rosbags(tmp_path / 'part_0', rows[:20], TOPICS, storage),
            write_rosbags(tmp_path / 'part_1', rows[20:], TOPICS, storage)])
        if 'without' in layout:
            (bag / 'metadata.yaml').unlink()
        return bag
    bag = write_rosbags(tmp_path / 'rec', items(), TOPICS, storage)
    if layout.startswith('bare'):
        (file,) = [p for p in bag.iterdir() if p.name != 'metadata.yaml']
        return file
    return bag


def info(argv, capsys):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


LAYOUTS = ['mcap', 'sqlite3', 'split mcap', 'split sqlite3', 'split mcap without metadata.yaml',
           'split sqlite3 without metadata.yaml', 'bare .mcap', 'bare .db3 sqlite3']


@pytest.mark.parametrize('layout', LAYOUTS)
def test_json_counts_every_topic_of_every_layout_as_written(tmp_path, capsys, layout):
    bag = write_layout(tmp_path, layout)
    code, out, _ = info([bag, '--json'], capsys)
    assert code == 0
    desc = json.loads(out)
    assert {t: v['count'] for t, v in desc['topics'].items()} == COUNTS
    assert desc['topics']['/bacal/run/status'] == {'type': 'std_msgs/msg/String', 'count': 0}
    assert desc['topics'][SERVICE_EVENT]['type'] == 'bacal_test/srv/SetFace_Event'
    assert desc['services'] == {'/bacal_face/set_face': {'type': 'bacal_test/srv/SetFace',
                                                         'count': 4}}
    assert desc['messages'] == sum(COUNTS.values())
    assert desc['storage'] == ('sqlite3' if 'sqlite3' in layout else 'mcap')
    assert len(desc['files']) == (2 if layout.startswith('split') else 1)
    assert desc['start_ns'] == T0 and desc['end_ns'] == T0 + 29 * 10**8
    assert desc['duration_s'] == pytest.approx(2.9, abs=1e-9)


@pytest.mark.parametrize('layout', ['split mcap', 'sqlite3'])
def test_a_topic_whose_schema_does_not_parse_is_skipped_with_one_warning(tmp_path, layout):
    with Bag(write_layout(tmp_path, layout)) as bag:
        got = list(bag.messages())
        broken = [w for w in bag.warnings if '/bacal/broken' in w]
    assert [t for t, _, _ in got].count('/bacal/turntable/angle') == 30
    assert [m.data for t, _, m in got if t == '/bacal/run/face'] == [1, 2]
    assert len(broken) == 1
    assert 'topic /bacal/broken (bacal_test/msg/Broken) skipped: schema' in broken[0]
    assert 'does not parse' in broken[0]


def test_the_text_form_is_that_of_ros2_bag_info(tmp_path, capsys):
    code, out, _ = info([write_layout(tmp_path, 'split sqlite3')], capsys)
    assert code == 0
    lines = out.splitlines()
    assert lines[1] == 'Files:             part_0.db3'
    assert lines[2] == '                   part_1.db3'
    assert 'Storage id:        sqlite3' in lines
    assert 'Duration:          2.900000000s' in lines
    assert 'Messages:          35' in lines      # service events apart, as ros2 bag info does
    assert ('                   Topic: /bacal/run/status | Type: std_msgs/msg/String | Count: 0 '
            '| Serialization Format: cdr') in lines
    assert 'Service:           1' in lines
    assert lines[-1] == ('Service information: Service: /bacal_face/set_face | Type: '
                         'bacal_test/srv/SetFace | Event Count: 4 | Serialization Format: cdr')
    assert [n for n in lines if n.startswith('Start:')][0].endswith(
        f'({T0 // 10**9}.000000000)')


def test_a_recording_of_bacals_recorder_lists_its_topics(tmp_path, capsys):
    write_recording(tmp_path / 'run', n=100)
    code, out, _ = info([tmp_path / 'run', '--json'], capsys)
    assert code == 0
    assert {t: v['count'] for t, v in json.loads(out)['topics'].items()} == {
        '/bacal/turntable/angle': 100, '/bacal/accel/specific_force': 10, '/bacal/run/face': 1,
        '/diagnostics': 1}


@pytest.mark.parametrize('content,problem', [
    (None, 'no such file or directory'), (b'not a recording\n' * 4, 'not an MCAP file'),
    (b'SQLite format 3\x00' + bytes(200), 'sqlite3')])
def test_an_unreadable_recording_is_one_line_and_status_3(tmp_path, capsys, content, problem):
    path = tmp_path / ('bad.db3' if content and content.startswith(b'SQLite') else 'bad.mcap')
    if content is not None:
        path.write_bytes(content)
    code, out, err = info([path], capsys)
    assert code == 3 and out == ''
    assert err.count('\n') == 1 and err.startswith(f'info: {path}: ') and problem in err
