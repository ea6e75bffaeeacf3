"""System test: the live calibration of a virtual-stand run equals the replay of its recording.

The full graph runs as separate processes over pseudo-terminals, accelerated (``./bacal demo``:
virtual stand, turntable driver, accelerometer driver, estimator, recorder). The recording is
then re-estimated with ``./bacal replay`` and every parameter, its uncertainty and the alignment
matrix must equal the live calibration to 1e-9 relative: the run logic depends only on what was
recorded (message contents, stamps, and the estimator's ``run_inputs``).
"""

import os
from pathlib import Path
import signal
import subprocess
import sys

import numpy as np
import pytest
import yaml

from bacal_core.files.calfile import read_calibration
from bacal_core.run.session import NOT_ACCEPTED_EXIT

sys.path.insert(0, str(Path(__file__).resolve().parent))
from run_checks import assert_calibrated  # noqa: E402, I100

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
SPEED = 30
RTOL = 1e-9


def run_demo(out: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    proc = subprocess.Popen([str(REPO / 'bacal'), 'demo', '--output', str(out), '--scenario',
                             'short', '--speed', str(SPEED), '--timeout', '400'], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=480)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(30)
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


def replay(out: Path, target: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(REPO / 'bacal'), 'replay', str(out / 'recording'),
                           '--params-file', str(out / 'stand.yaml'), '--output', str(target),
                           *extra], capture_output=True, text=True, timeout=300)


def assert_same(live, again, rtol: float) -> None:
    assert again.names == live.names
    for name in live.names:
        for kind, x, y in (('value', live.values[name], again.values[name]),
                           ('sigma', live.sigmas[name], again.sigmas[name])):
            assert abs(x - y) <= rtol * max(abs(x), abs(y), 1e-300), (name, kind, x, y)
    np.testing.assert_allclose(again.C_stand_block, live.C_stand_block, rtol=0, atol=rtol)


@pytest.fixture
def demo_run(tmp_path_factory, ros_env) -> Path:
    env = dict(ros_env)
    env.pop('ROS_DOMAIN_ID')  # the demo leases a free one itself
    out = tmp_path_factory.mktemp('live') / 'run'
    result = run_demo(out, env)
    assert_calibrated(result.returncode, out / 'calibration.yaml', result.stderr + result.stdout)
    return out


def test_live_calibration_equals_the_replay_of_its_recording(demo_run, tmp_path):
    live = read_calibration(demo_run / 'calibration.yaml')
    result = replay(demo_run, tmp_path / 'replay.yaml')
    # the replay judges the same calibration the same way
    assert assert_calibrated(result.returncode, tmp_path / 'replay.yaml', result.stderr) == \
        yaml.safe_load((demo_run / 'calibration.yaml').read_text())['acceptance']
    assert 'the dwells of the last live estimate' in result.stderr
    again = read_calibration(tmp_path / 'replay.yaml')
    assert_same(live, again, RTOL)
    doc = yaml.safe_load((tmp_path / 'replay.yaml').read_text())
    assert doc['provenance']['source'] == 'replay'

    # the model options can be changed for re-estimation: drift adds d_x, d_y, d_z
    # (three more parameters widen the σ, so the file may miss a requirement: then it is written
    # but not accepted, and the exit status and the file say the same)
    drift = replay(demo_run, tmp_path / 'drift.yaml', '--drift', '--initializer', 'nominal')
    assert drift.returncode in (0, NOT_ACCEPTED_EXIT), drift.stderr
    acceptance = yaml.safe_load((tmp_path / 'drift.yaml').read_text())['acceptance']
    if drift.returncode == NOT_ACCEPTED_EXIT:
        assert acceptance['status'] == 'not_accepted' and acceptance['reasons']
        last = drift.stderr.strip().splitlines()[-1]
        assert 'NOT ACCEPTED' in last and acceptance['reasons'][0] in last
    else:
        assert acceptance == {'status': 'accepted', 'reasons': []}
    assert {'d_x', 'd_y', 'd_z'} <= set(read_calibration(tmp_path / 'drift.yaml').names)
