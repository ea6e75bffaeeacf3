"""System checks of recordings: the graph recorded, replayed, and recorded by ros2 bag record.

The real graph recorded and record -> play -> record lossless: both record with the installed
``recorder`` executable and check every message with the ``rosbags`` reader and the
CRC-validating MCAP reader, the tools outsiders open the files with. A recording shaped as
``ros2 bag record`` writes it replays to the recorder's calibration.
"""

import math
from pathlib import Path
import statistics
import subprocess
import sys
import time

import pytest
from rclpy.qos import (QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile,
                       QoSReliabilityPolicy)
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String, UInt8
import yaml

from bacal_core.recording.reader import Bag
from bacal_core.recording.selection import KNOWN_TOPICS
from bacal_core.recording.writer import BagWriter
from bacal_ros import qos

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'ros2_ws' / 'src' / 'bacal_core'
                       / 'test'))
from bag_checks import (check_with_outside_readers, LATCHED, run_items,  # noqa: E402, I100
                        RUN_TOPICS, STAND, VOLATILE, write_bag, write_rosbags)
from run_streams import synthetic_run as synthetic_calibration_run  # noqa: E402, I100

REPO = Path(__file__).resolve().parents[1]
QOS_OVERRIDES = REPO / 'ros2_ws' / 'src' / 'bacal_recording' / 'config' / 'ros2_bag_qos.yaml'

CONTRACT = {'/bacal/turntable/angle': 'sensor_msgs/msg/JointState',
            '/bacal/accel/specific_force': 'sensor_msgs/msg/Imu',
            '/bacal/run/face': 'std_msgs/msg/UInt8'}


def recorder(processes, executable, name: str, out: Path, *params: str):
    return processes.start(name, [str(executable('bacal_recording', 'recorder')), '--ros-args',
                                  '-p', f'output_dir:={out}', '-p', 'discovery_period_s:=0.2',
                                  *params])


@pytest.mark.ros
def test_recording_of_the_virtual_stand_graph_opens_everywhere(processes, executable,
                                                               wait_for, tmp_path):
    tty = tmp_path / 'tty'
    out = tmp_path / 'recording'
    processes.start('stand', [str(executable('bacal_sim', 'virtual_stand')), '--scenario',
                              'short', '--speed', '30', '--tty-dir', str(tty), '--seed', '3'])
    rec = recorder(processes, executable, 'recorder', out, '-p', 'use_sim_time:=true',
                   '-p', 'scenario:=short')
    processes.start('face', [str(executable('bacal_bringup', 'face')), '--ros-args',
                             '-p', 'use_sim_time:=true'])
    wait_for(lambda: (tty / 'accel').exists() and (tty / 'turntable').exists(), 60,
             what='the virtual stand ports')
    sim_time = ['-p', 'use_sim_time:=true', '-p', 'autostart:=true']
    table = processes.start('turntable', [
        str(executable('bacal_turntable', 'turntable_driver')), '--ros-args',
        '-p', f'port:={tty / "turntable"}', *sim_time])
    accel = processes.start('accel', [
        str(executable('bacal_accel', 'accel_driver')), '--ros-args',
        '-p', f'port:={tty / "accel"}', *sim_time])
    wait_for(lambda: 'recording /bacal/accel/specific_force' in processes.log('recorder'), 60,
             what='the accelerometer windows to be recorded')
    time.sleep(3.0)
    for proc in (table, accel):
        processes.stop(proc)
    assert processes.stop(rec) == 0, processes.log('recorder')
    counts = check_with_outside_readers(out)
    assert '/clock' not in counts
    assert counts.get('/diagnostics', 0) > 0
    with Bag(out) as b:
        for topic, type_name in CONTRACT.items():
            assert b.topics[topic].type_name == type_name
            assert b.topics[topic].message_count > 0, topic
        assert b.topics['/bacal/run/face'].transient_local
        assert b.metadata['scenario'] == 'short'
        lags = []
        for _, log_time, msg in b.messages(['/bacal/turntable/angle']):
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            lags.append((log_time - stamp) / 1e9)
    # Log times are the graph's simulated time (speed 30), not the wall clock.
    assert abs(statistics.median(lags)) < 3.0, f'median recording lag {statistics.median(lags)}'


def synthetic_run(directory: Path) -> list[tuple[str, int, bytes]]:
    """Write 3 s of a run (angles 50 Hz, windows 5 Hz, latched face and result)."""
    volatile = dict(VOLATILE, depth=100)
    writer = BagWriter(directory, custom_data={'scenario': 'synthetic'})
    for topic, type_name in CONTRACT.items():
        writer.add_topic(topic, type_name, [LATCHED if topic == '/bacal/run/face' else volatile])
    writer.add_topic('/bacal/estimator/result', 'std_msgs/msg/String', [LATCHED])
    t0 = 1_700_000_000 * 1_000_000_000
    items = [('/bacal/run/face', t0, UInt8(data=1))]
    for i in range(150):
        t = t0 + 100_000_000 + i * 20_000_000
        angle = JointState(name=['turntable'], position=[math.radians(i / 10)],
                           velocity=[0.0], effort=[0.0])
        angle.header.stamp.sec, angle.header.stamp.nanosec = divmod(t, 1_000_000_000)
        items.append(('/bacal/turntable/angle', t, angle))
        if i % 10 == 5:
            window = Imu()
            window.header.stamp = angle.header.stamp
            window.linear_acceleration.z = 9.80665 + i * 1e-6
            window.linear_acceleration_covariance = [1e-10] * 9
            window.orientation_covariance[0] = -1.0
            window.angular_velocity_covariance[0] = -1.0
            items.append(('/bacal/accel/specific_force', t, window))
    items.append(('/bacal/estimator/result', t0 + 3_200_000_000,
                  String(data='format: bacal-calibration/1\n')))
    written = []
    for topic, t, msg in items:
        data = serialize_message(msg)
        writer.write(topic, t, data)
        written.append((topic, t, data))
    writer.close()
    return written


@pytest.mark.ros
def test_play_then_record_gives_the_same_messages_on_the_same_timeline(
        processes, executable, wait_for, tmp_path):
    original = tmp_path / 'original'
    written = synthetic_run(original)
    copy = tmp_path / 'copy'
    rec = recorder(processes, executable, 'recorder', copy, '-p', 'use_sim_time:=true')
    wait_for(lambda: 'recording /bacal' in processes.log('recorder'), 30, what='the recorder')
    play = processes.run('play', [str(executable('bacal_recording', 'play')), str(original),
                                  '--speed', '2', '--delay', '0.5', '--linger', '1.5',
                                  '--wait-for-subscribers', '30'],
                         timeout=60)
    assert play.returncode == 0, play.stderr
    time.sleep(0.5)
    assert processes.stop(rec) == 0, processes.log('recorder')
    check_with_outside_readers(copy)
    with Bag(original) as a, Bag(copy) as b:
        assert b.topics['/bacal/run/face'].transient_local
        assert b.topics['/bacal/estimator/result'].transient_local
        for topic in [*CONTRACT, '/bacal/estimator/result']:
            before = list(a.messages([topic]))
            after = list(b.messages([topic]))
            assert [repr(m) for _, _, m in after] == [repr(m) for _, _, m in before], topic
            if topic == '/bacal/turntable/angle':
                shifts = [(t2 - t1) / 1e9 for (_, t1, _), (_, t2, _) in zip(before, after)]
    played = [*CONTRACT, '/bacal/estimator/result']
    assert len(written) == sum(1 for _ in Bag(copy).raw_messages(played))
    # Re-recorded under the played /clock: the copy keeps the original timeline.
    assert abs(statistics.median(shifts)) < 0.05, f'median shift {statistics.median(shifts)} s'
    assert max(abs(s) for s in shifts) < 0.5


def test_the_ros2_bag_qos_overrides_make_every_latched_topic_transient_local():
    overrides = yaml.safe_load(QOS_OVERRIDES.read_text())
    latched = {t: kind for t, (_, kind) in KNOWN_TOPICS.items() if kind in ('latched', 'history')}
    assert set(latched) <= set(overrides)
    for topic, profile in overrides.items():
        # As ros2 bag record reads the file (ros2bag.api.interpret_dict_as_qos_profile).
        parsed = QoSProfile(history=QoSHistoryPolicy.get_from_short_key(profile['history']),
                            depth=profile['depth'],
                            reliability=QoSReliabilityPolicy.get_from_short_key(
                                profile['reliability']),
                            durability=QoSDurabilityPolicy.get_from_short_key(
                                profile['durability']))
        assert parsed.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL, topic
        assert parsed.reliability == QoSReliabilityPolicy.RELIABLE, topic
        if topic in latched:
            assert parsed.depth == {'latched': qos.LATCHED, 'history': qos.HISTORY}[
                latched[topic]].depth, topic


def test_a_ros2_bag_record_recording_replays_like_the_recorders(tmp_path):
    """A recording as ros2 bag record leaves it: rosbag2's metadata.yaml, no bacal metadata."""
    streams = synthetic_calibration_run()
    live = [(0, {'kind': 'parameters', 'stamp_ns': 0, 'parameters': dict(STAND)})]
    ours = write_bag(tmp_path / 'recorder', streams.events(), live)
    topics = dict(RUN_TOPICS, **{'/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
                                 '/rosout': 'rcl_interfaces/msg/Log'})
    theirs = write_rosbags(tmp_path / 'ros2_bag_record', run_items(streams.events(), live),
                           topics)
    with Bag(theirs) as bag:
        assert bag.metadata == {} and 'bacal' not in bag.mcap_metadata
        assert bag.topics['/rosout'].message_count == 0
        assert bag.topics['/bacal/run/face'].transient_local
    stand = tmp_path / 'stand.yaml'
    stand.write_text(yaml.safe_dump({'bacal_estimator': {'ros__parameters': STAND}}))
    calibrations = []
    for bag in (ours, theirs):
        out = tmp_path / f'{bag.name}.yaml'
        done = subprocess.run(['./bacal', 'replay', str(bag), '--params-file', str(stand),
                               '--output', str(out)], cwd=REPO, capture_output=True, text=True,
                              timeout=180)
        assert done.returncode == 0, done.stderr
        assert 'replay: 12 dwells' in done.stderr
        calibrations.append(yaml.safe_load(out.read_text())['parameters'])
    assert calibrations[0] == calibrations[1]
