"""System test: ``./bacal demo`` end to end on the short scenario, and its Ctrl-C behaviour.

The demo starts the virtual stand and the whole graph as separate processes over ptys; the
calibration must lie within 5σ of the scenario's truth in every parameter (mounting angles
compared through the alignment matrices), the recording must open with ``rosbags`` and the report
must carry its figures.
"""

import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

import pytest
from rosbags.highlevel import AnyReader

from bacal_core.files.calfile import read_calibration
from bacal_core.files.truth import read_truth
from bacal_core.recording.reader import Bag
from bacal_core.report.content import from_calibration, truth_rows

sys.path.insert(0, str(Path(__file__).resolve().parent))
from run_checks import assert_calibrated  # noqa: E402, I100

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
SPEED = 30


def demo(out: Path, env: dict[str, str], *extra: str, stdout=subprocess.PIPE) -> subprocess.Popen:
    return subprocess.Popen([str(REPO / 'bacal'), 'demo', '--output', str(out), '--scenario',
                             'short', '--speed', str(SPEED), *extra], env=env,
                            stdout=stdout, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


@pytest.fixture
def demo_env(ros_env):
    env = dict(ros_env)
    env.pop('ROS_DOMAIN_ID')  # the demo leases a free one itself
    return env


def test_demo_calibrates_records_and_reports(tmp_path, ros_env):
    out = tmp_path / 'demo'
    proc = demo(out, ros_env, '--timeout', '400')
    try:
        # any run can be followed from its topics: the monitor sees this one's status
        monitor = subprocess.run([str(REPO / 'bacal'), 'monitor', '--plain', '--count', '5',
                                  '--timeout', '120'], env=ros_env, capture_output=True,
                                 text=True, timeout=180)
        assert monitor.returncode == 0, monitor.stderr
        assert re.search(r'^(\[ *[0-9:]+\] )?block (not mounted|mounted on face [12])$',
                         monitor.stdout, re.MULTILINE), monitor.stdout
        stdout, stderr = proc.communicate(timeout=480)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(30)
    assert_calibrated(proc.returncode, out / 'calibration.yaml', stderr + stdout)
    assert f'ROS_DOMAIN_ID={ros_env["ROS_DOMAIN_ID"]},' in stdout
    for line in ('recording', 'calibration', 'report'):
        assert re.search(rf'^  {line} +{re.escape(str(out))}', stdout, re.MULTILINE), stdout

    cal = read_calibration(out / 'calibration.yaml')
    truth = read_truth(out / 'truth.yaml')
    rows = truth_rows(from_calibration(cal, truth))
    assert sorted(r[0] for r in rows) == sorted(cal.names[:24])
    worst = max(rows, key=lambda r: abs(r[4]))
    assert abs(worst[4]) < 5.0, f'{worst[0]} is {worst[4]:+.2f} sigma from the truth'

    with AnyReader([out / 'recording']) as reader:
        topics = {c.topic: c for c in reader.connections}
        for topic in ('/bacal/turntable/angle', '/bacal/accel/specific_force',
                      '/bacal/run/face', '/bacal/estimator/result', '/bacal/run/status',
                      '/rosout'):
            assert topic in topics, sorted(topics)
        faces = [reader.deserialize(raw, c.msgtype).data for c, _, raw in
                 reader.messages(connections=[topics['/bacal/run/face']])]
        imu = next(reader.messages(connections=[topics['/bacal/accel/specific_force']]))
        msg = reader.deserialize(imu[2], imu[0].msgtype)
    assert faces[0] == 1 and 2 in faces
    with Bag(out / 'recording') as bag:
        assert bag.metadata['stand_params_file'] == str(out / 'stand.yaml')
        assert bag.metadata['stand_parameters'] == (out / 'stand.yaml').read_text()
    assert msg.orientation_covariance[0] == -1.0

    html = (out / 'report.html').read_text()
    assert len(re.findall(r'<img alt="[^"]+" src="data:image/png;base64,', html)) == 5
    assert 'Estimate against the simulated truth' in html
    assert 'Control test against the simulated truth (noise-free)' in html
    assert 'Not in this calibration file' not in html
    assert (out / 'report.md').is_file()
    for name in ('virtual_stand', 'turntable', 'accel', 'estimator', 'recorder'):
        assert (out / 'logs' / f'{name}.log').stat().st_size > 0, name

    # a replayed calibration gets the same report, from the report tool
    replayed = tmp_path / 'replayed.yaml'
    replay = subprocess.run([str(REPO / 'bacal'), 'replay', str(out / 'recording'), '--output',
                             str(replayed)], env=ros_env, capture_output=True, text=True,
                            timeout=120)
    assert replay.returncode == 0, replay.stderr
    tool = subprocess.run([str(REPO / 'bacal'), 'report', str(replayed), '--truth',
                           str(out / 'truth.yaml'), '-o', str(tmp_path / 'replayed.html')],
                          env=ros_env, capture_output=True, text=True, timeout=120)
    assert tool.returncode == 0, tool.stderr
    again = (tmp_path / 'replayed.html').read_text()
    assert len(re.findall(r'src="data:image/png;base64,', again)) == 5
    # bit-for-bit equality of replay and live is the replay tests' business; here the replayed
    # calibration must tell the same story (every parameter within 0.5 sigma of the live one)
    live = read_calibration(out / 'calibration.yaml')
    other = read_calibration(replayed)
    worst = max(cal.names[:24], key=lambda n: abs(other.values[n] - live.values[n])
                / live.sigmas[n])
    assert abs(other.values[worst] - live.values[worst]) < 0.5 * live.sigmas[worst], worst


def test_ctrl_c_stops_every_process_and_keeps_the_recording(tmp_path, demo_env):
    out = tmp_path / 'demo'
    printed = tmp_path / 'stdout.txt'
    with open(printed, 'w') as sink:
        proc = demo(out, demo_env, stdout=sink)
    try:
        deadline = time.monotonic() + 120
        while not (out / 'recording' / 'recording_0.mcap').exists() or \
                'accel_driver: active' not in printed.read_text():
            assert proc.poll() is None, proc.stderr.read()
            assert time.monotonic() < deadline, 'the demo did not get going'
            time.sleep(0.2)
        time.sleep(2)
        before = printed.read_text()
        assert 'calibration done' not in before, 'the run ended before Ctrl-C'
        os.kill(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, stderr + printed.read_text()[-2000:]
    assert 'interrupted; every process stopped, the recording is kept' in stderr
    assert 'Traceback' not in stderr
    assert (out / 'recording' / 'metadata.yaml').is_file(), 'the recorder did not finish'
    with AnyReader([out / 'recording']) as reader:
        assert reader.message_count > 0
    left = subprocess.run(['pgrep', '-f', str(out)], capture_output=True, text=True).stdout
    assert left == '', f'processes left running: {left}'
