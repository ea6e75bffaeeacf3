"""Process tests of the recorder and play executables (each on its own ROS_DOMAIN_ID)."""

import json
import math
from pathlib import Path
import re
import signal
import sys
import time

from ament_index_python.packages import get_package_share_directory
import pytest
from rclpy.duration import Duration, Infinite
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String, UInt8
import yaml

from bacal_core.recording.metadata import INFINITE_DURATION
from bacal_core.recording.reader import Bag
from bacal_core.recording.writer import BagWriter
from bacal_recording.recorder_node import matching_qos, qos_to_dict

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'bacal_core' / 'test'))
from bag_checks import check_with_outside_readers, LATCHED, VOLATILE  # noqa: E402, I100

pytestmark = pytest.mark.ros

PEER = str(Path(__file__).resolve().parent / 'recording_peer.py')
STAND_YAML = '/**:\n  ros__parameters:\n    gamma_deg: 45.0\n    delta_arcsec: 12.5\n'


def start_recorder(processes, executable, tmp_path: Path, out: Path, *extra: str,
                   name: str = 'recorder'):
    """Start the recorder on its shipped config plus a stand file, as bringup does."""
    params = tmp_path / 'stand.yaml'
    params.write_text(STAND_YAML)
    shipped = Path(get_package_share_directory('bacal_recording')) / 'config' / 'recorder.yaml'
    proc = processes.start(name, [
        str(executable('bacal_recording', 'recorder')), '--ros-args',
        '--params-file', str(shipped), '--params-file', str(params),
        '-p', f'output_dir:={out}', '-p', 'scenario:=unit-test',
        '-p', 'discovery_period_s:=0.2', *extra])
    return proc


def test_recorder_subscribes_with_a_qos_every_publisher_can_serve():
    latched = {'reliability': 'reliable', 'durability': 'transient_local'}
    volatile = {'reliability': 'reliable', 'durability': 'volatile'}
    best_effort = {'reliability': 'best_effort', 'durability': 'volatile'}
    qos = matching_qos([latched, latched], 7)
    assert (qos.durability, qos.reliability, qos.depth) == (
        DurabilityPolicy.TRANSIENT_LOCAL, ReliabilityPolicy.RELIABLE, 7)
    assert matching_qos([latched, volatile], 1).durability == DurabilityPolicy.VOLATILE
    assert matching_qos([volatile, best_effort], 1).reliability == ReliabilityPolicy.BEST_EFFORT


def test_offered_qos_converts_to_the_rosbag2_v9_form():
    offered = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         reliability=ReliabilityPolicy.RELIABLE, deadline=Infinite,
                         lifespan=Duration(seconds=2, nanoseconds=5))
    assert qos_to_dict(offered) == {
        'history': 'keep_last', 'depth': 1, 'reliability': 'reliable',
        'durability': 'transient_local', 'deadline': INFINITE_DURATION,
        'lifespan': {'sec': 2, 'nsec': 5}, 'liveliness': 'system_default',
        'liveliness_lease_duration': {'sec': 0, 'nsec': 0},
        'avoid_ros_namespace_conventions': False}


@pytest.mark.parametrize('stop_signal', [signal.SIGINT, signal.SIGTERM])
def test_recorder_records_contract_topics_and_finishes_on_signal(
        processes, executable, wait_for, tmp_path, stop_signal):
    out = tmp_path / 'rec'
    pub = processes.start('pub', [sys.executable, PEER, 'publish', '--count', '150',
                                  '--rate', '50', '--face', '2', '--wait', '30',
                                  '--hold', '1'])
    recorder = start_recorder(processes, executable, tmp_path, out)
    wait_for(lambda: 'published 150' in processes.log('pub'), 30, what='the publisher')
    pub.wait(10)
    time.sleep(0.5)
    recorder.send_signal(stop_signal)
    assert recorder.wait(20) == 0, processes.log('recorder')
    assert (out / 'metadata.yaml').is_file()
    info = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    topics = {e['topic_metadata']['name']: e for e in info['topics_with_message_count']}
    assert '/not_bacal/chatter' not in topics
    assert {'/bacal/run/face', '/bacal/run/status', '/bacal/turntable/angle',
            '/bacal/accel/specific_force'} <= set(topics)
    face_qos = topics['/bacal/run/face']['topic_metadata']['offered_qos_profiles'][0]
    assert face_qos['durability'] == 'transient_local'
    assert info['custom_data']['scenario'] == 'unit-test'
    assert info['custom_data']['stand_parameters'] == STAND_YAML
    assert info['custom_data']['software_version']
    counts = check_with_outside_readers(out)
    assert counts == {name: e['message_count'] for name, e in topics.items()}
    assert sum(counts.values()) == info['message_count'] == info['files'][0]['message_count']
    with Bag(out) as b:
        face = [m.data for _, _, m in b.messages(['/bacal/run/face'])]
        positions = [m.position[0] for _, _, m in b.messages(['/bacal/turntable/angle'])]
        assert b.metadata['stand_parameters'] == STAND_YAML
    assert face == [2], 'the latched face published before the recorder started'
    assert positions == [i * 1e-3 for i in range(150)]


def test_recorder_killed_hard_loses_at_most_a_few_seconds(processes, executable, wait_for,
                                                          tmp_path):
    out = tmp_path / 'rec'
    recorder = start_recorder(processes, executable, tmp_path, out,
                              '-p', 'flush_period_s:=1.0')
    wait_for(lambda: 'recording /bacal' in processes.log('recorder'), 30, what='the recorder')
    processes.start('pub', [sys.executable, PEER, 'publish', '--count', '1000',
                            '--rate', '100', '--wait', '1.0', '--hold', '0'])
    wait_for(lambda: 'recording /bacal/turntable/angle' in processes.log('recorder'), 30,
             what='the angle subscription')
    time.sleep(4.0)
    killed_at = time.time()
    recorder.send_signal(signal.SIGKILL)
    recorder.wait(10)
    assert not (out / 'metadata.yaml').exists()
    with Bag(out) as b:
        angles = [m for _, _, m in b.messages(['/bacal/turntable/angle'])]
        assert len(b.warnings) == 1 and 'writer died' in b.warnings[0]
        assert b.metadata['scenario'] == 'unit-test'
    assert len(angles) > 100
    positions = [round(m.position[0] * 1e3) for m in angles]
    assert positions == list(range(positions[0], positions[0] + len(positions)))
    last_stamp = angles[-1].header.stamp.sec + angles[-1].header.stamp.nanosec * 1e-9
    assert killed_at - last_stamp < 2.5, f'lost {killed_at - last_stamp:.2f} s'


@pytest.mark.parametrize('stop_signal', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_messages_pour_in_still_finishes_the_recording(
        processes, executable, wait_for, tmp_path, stop_signal):
    # rclpy's own handlers raised KeyboardInterrupt inside take_message or shut the context
    # down under a callback; the race is likeliest while messages arrive as fast as they can,
    # so each attempt signals a fresh recorder at another moment of the flood.
    processes.start('pub', [sys.executable, PEER, 'publish', '--count', '60000',
                            '--rate', '2000', '--wait', '30', '--hold', '0'])
    for attempt in range(3):
        out = tmp_path / f'rec{attempt}'
        name = f'recorder{attempt}'
        proc = start_recorder(processes, executable, tmp_path, out, name=name)
        wait_for(lambda: 'recording /bacal/turntable/angle' in processes.log(name), 30,
                 what=f'attempt {attempt}: the angle subscription')
        time.sleep(0.5 + 0.2 * attempt)
        proc.send_signal(stop_signal)
        code = proc.wait(20)
        log = processes.log(name)
        assert code == 0, f'attempt {attempt}: status {code}\n{log[-3000:]}'
        assert 'Traceback' not in log, f'attempt {attempt}:\n{log[-3000:]}'
        assert (out / 'metadata.yaml').is_file(), f'attempt {attempt}:\n{log[-3000:]}'
        info = yaml.safe_load((out / 'metadata.yaml').read_text())
        info = info['rosbag2_bagfile_information']
        counts = check_with_outside_readers(out)
        assert counts == {e['topic_metadata']['name']: e['message_count']
                          for e in info['topics_with_message_count']}
        assert counts['/bacal/turntable/angle'] > 100, f'attempt {attempt}: {counts}'


def test_recorder_refuses_an_existing_output(processes, executable, tmp_path):
    out = tmp_path / 'exists'
    out.mkdir()
    result = processes.run('recorder', [str(executable('bacal_recording', 'recorder')),
                                        '--ros-args', '-p', f'output_dir:={out}'], timeout=30)
    assert result.returncode == 2
    assert f'recorder: {out}: exists already' in result.stderr
    assert 'Traceback' not in result.stderr


def test_recorder_refuses_relative_topic_names(processes, executable, tmp_path):
    result = processes.run('recorder', [str(executable('bacal_recording', 'recorder')),
                                        '--ros-args', '-p', f'output_dir:={tmp_path / "rec"}',
                                        '-p', 'topics:=[bacal]'], timeout=30)
    assert result.returncode == 2
    assert "recorder: topics must be absolute topic names (at least one), got ['bacal']" in \
        result.stderr
    assert not (tmp_path / 'rec').exists()


def test_recorder_refuses_an_unreadable_stand_file(processes, executable, tmp_path):
    missing = tmp_path / 'no_stand.yaml'
    result = processes.run('recorder', [str(executable('bacal_recording', 'recorder')),
                                        '--ros-args', '-p', f'output_dir:={tmp_path / "rec"}',
                                        '-p', f'stand_params_file:={missing}'], timeout=30)
    assert result.returncode == 2
    assert f"recorder: stand_params_file '{missing}' cannot be read" in result.stderr
    assert 'Traceback' not in result.stderr
    assert not (tmp_path / 'rec').exists()


def write_playable(directory: Path, n: int = 100, step_ns: int = 20_000_000) -> int:
    writer = BagWriter(directory)
    writer.add_topic('/bacal/run/face', 'std_msgs/msg/UInt8', [LATCHED])
    writer.add_topic('/bacal/estimator/result', 'std_msgs/msg/String', [LATCHED])
    writer.add_topic('/bacal/turntable/angle', 'sensor_msgs/msg/JointState', [VOLATILE])
    t0 = 1_000_000_000_000
    writer.write('/bacal/run/face', t0, serialize_message(UInt8(data=1)))
    for i in range(n):
        msg = JointState(name=['turntable'], position=[i * 1e-3], velocity=[0.0],
                         effort=[math.nan])
        writer.write('/bacal/turntable/angle', t0 + i * step_ns, serialize_message(msg))
    writer.write('/bacal/estimator/result', t0 + n * step_ns,
                 serialize_message(String(data='format: bacal-calibration/1\n')))
    writer.close()
    return t0


def test_play_republishes_with_clock_and_recorded_qos(processes, executable, wait_for,
                                                      tmp_path):
    rec = tmp_path / 'rec'
    t0 = write_playable(rec)
    early = processes.start('early', [sys.executable, PEER, 'listen', '--duration', '20',
                                      '--latched', '/bacal/run/face',
                                      '--latched', '/bacal/estimator/result',
                                      '/bacal/turntable/angle', '/bacal/run/face',
                                      '/bacal/estimator/result', '/clock'])
    wait_for(lambda: 'listening' in processes.log('early'), 30, what='the listener')
    play = processes.start('play', [str(executable('bacal_recording', 'play')), str(rec),
                                    '--speed', '4', '--delay', '0.5', '--linger', '12',
                                    '--wait-for-subscribers', '20'])
    wait_for(lambda: 'played 102 messages' in processes.log('play'), 30, what='playback')
    late = processes.start('late', [sys.executable, PEER, 'listen', '--duration', '10',
                                    '--until-all',
                                    '--latched', '/bacal/estimator/result',
                                    '--latched', '/bacal/run/face',
                                    '/bacal/estimator/result', '/bacal/run/face'])
    late.wait(30)
    play.wait(30)
    assert play.returncode == 0, processes.log('play')
    early.wait(30)
    got = json.loads(processes.log('early').splitlines()[-1])
    assert got['/bacal/turntable/angle'] == [i * 1e-3 for i in range(100)]
    assert got['/bacal/run/face'] == [1]
    clocks = got['/clock']
    assert clocks == sorted(clocks) and len(clocks) > 20
    assert clocks[0] >= t0 and clocks[-1] == t0 + 100 * 20_000_000
    late_got = json.loads(processes.log('late').splitlines()[-1])
    assert late_got['/bacal/estimator/result'] == ['format: bacal-calibration/1\n']
    assert late_got['/bacal/run/face'] == [1]


def test_play_paces_at_the_chosen_speed(processes, executable, tmp_path):
    rec = tmp_path / 'rec'
    write_playable(rec, n=100, step_ns=40_000_000)
    result = processes.run('play', [str(executable('bacal_recording', 'play')), str(rec),
                                    '--speed', '2', '--delay', '0', '--linger', '0'], timeout=60)
    assert result.returncode == 0, result.stderr
    stamps = {}
    for line in result.stderr.splitlines():
        match = re.match(r'\[INFO\] \[([0-9.]+)\] \[bacal_play\]: (playing|played) ', line)
        if match:
            stamps[match.group(2)] = float(match.group(1))
    elapsed = stamps['played'] - stamps['playing']
    assert 1.95 <= elapsed < 3.0, f'4 s of recording at speed 2 took {elapsed:.2f} s'


@pytest.mark.parametrize('content,problem', [
    (None, 'no such file or directory'),
    (b'not a recording at all', 'not an MCAP file'),
])
def test_play_reports_a_bad_recording_in_one_line(processes, executable, tmp_path,
                                                  content, problem):
    path = tmp_path / 'x.mcap'
    if content is not None:
        path.write_bytes(content)
    result = processes.run('play', [str(executable('bacal_recording', 'play')), str(path),
                                    '--delay', '0', '--linger', '0'], timeout=60)
    assert result.returncode == 1
    assert result.stderr.strip().splitlines()[-1].startswith(f'play: {path}: {problem}')
    assert 'Traceback' not in result.stderr


@pytest.mark.parametrize('stop_signal', [signal.SIGINT, signal.SIGTERM])
def test_play_stops_cleanly_on_a_signal(processes, executable, wait_for, tmp_path, stop_signal):
    rec = tmp_path / 'rec'
    write_playable(rec, n=500, step_ns=100_000_000)
    play = processes.start('play', [str(executable('bacal_recording', 'play')), str(rec),
                                    '--delay', '0.5'])
    wait_for(lambda: 'playing' in processes.log('play'), 30, what='playback to start')
    time.sleep(1.0)
    play.send_signal(stop_signal)
    assert play.wait(10) == 0, processes.log('play')
    assert 'Traceback' not in processes.log('play')
