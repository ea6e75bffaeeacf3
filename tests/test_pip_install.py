"""bacal_core installed with pip into a plain venv without ROS: the tools work there.

An analyst re-estimating recordings on a laptop has no ROS: ``pip install
ros2_ws/src/bacal_core`` must bring the method, the recording reader, replay, report and design
with their console commands. The venv is made from the base interpreter, without the bacal
environment's site-packages, and its pins come from requirements.lock.
"""

from pathlib import Path
import shutil
import subprocess
import sys

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
CORE_TEST = REPO / 'ros2_ws' / 'src' / 'bacal_core' / 'test'
sys.path.insert(0, str(CORE_TEST))
from run_streams import synthetic_run, TRUTH  # noqa: E402, I100
from test_replay import params, write_bag  # noqa: E402, I100

pytestmark = pytest.mark.slow


@pytest.fixture(scope='module')
def plain_venv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Give a venv holding bacal_core and its dependencies only, installed with pip."""
    root = tmp_path_factory.mktemp('plain')
    venv = root / 'venv'
    # pip builds in the source folder (build/, *.egg-info): give it a copy, not the workspace.
    source = shutil.copytree(REPO / 'ros2_ws' / 'src' / 'bacal_core', root / 'bacal_core',
                             ignore=shutil.ignore_patterns('__pycache__', 'test'))
    base = getattr(sys, '_base_executable', sys.executable)
    subprocess.run([base, '-m', 'venv', str(venv)], check=True)
    done = subprocess.run([str(venv / 'bin' / 'python'), '-m', 'pip', 'install', '--quiet',
                           '--disable-pip-version-check', '-c', str(REPO / 'requirements.lock'),
                           str(source)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return venv


def run(venv: Path, *argv: str | Path) -> subprocess.CompletedProcess:
    env = {'PATH': f'{venv / "bin"}:/usr/bin:/bin', 'HOME': str(venv.parent)}
    return subprocess.run([str(a) for a in argv], capture_output=True, text=True, env=env,
                          cwd=venv.parent, timeout=300)


def test_the_venv_has_no_ros(plain_venv):
    done = run(plain_venv, plain_venv / 'bin' / 'python', '-c', 'import rclpy')
    assert done.returncode != 0 and "No module named 'rclpy'" in done.stderr
    done = run(plain_venv, plain_venv / 'bin' / 'python', '-c',
               'import bacal_core.tools.replay, sys; '
               "print(sorted(m for m in sys.modules if m.endswith('_msgs') or 'rclpy' in m))")
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == '[]'


def test_bacal_replay_re_estimates_a_recording_without_ros(plain_venv, tmp_path):
    bag = write_bag(tmp_path / 'rec', synthetic_run().events())
    out = tmp_path / 'cal.yaml'
    done = run(plain_venv, plain_venv / 'bin' / 'bacal-replay', bag, '--params-file',
               params(tmp_path), '--output', out)
    assert done.returncode == 0, done.stderr
    assert 'replay: 12 dwells' in done.stderr
    doc = yaml.safe_load(out.read_text())
    assert doc['format'] == 'bacal-calibration/1'
    for name in ('b_y', 'm_x', 'eta_yz', 'beta_x', 'chi'):
        p = doc['parameters'][name]
        assert abs(p['value'] - TRUTH.report()[name]) < 6 * p['sigma'] + 1e-6, name

    report = tmp_path / 'report.html'
    done = run(plain_venv, plain_venv / 'bin' / 'bacal-report', out, '-o', report)
    assert done.returncode == 0, done.stderr
    assert '<html' in report.read_text()[:500].lower()


def test_bacal_design_predicts_a_plan_without_ros(plain_venv):
    done = run(plain_venv, plain_venv / 'bin' / 'bacal-design', '--step-deg', '45')
    assert done.returncode == 0, done.stderr
    assert 'b_x' in done.stdout


def test_bad_arguments_give_one_line_and_status_2(plain_venv, tmp_path):
    done = run(plain_venv, plain_venv / 'bin' / 'bacal-replay', tmp_path / 'missing')
    assert done.returncode != 0
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert 'Traceback' not in done.stderr
