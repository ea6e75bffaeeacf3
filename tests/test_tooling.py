"""Checks of the non-Python parts: the front door, CI entry point and the docker files."""

from pathlib import Path
import shutil
import subprocess

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
SHELL_SCRIPTS = ['bacal', '.ci/run', 'docker/entrypoint.sh', 'docker/smoke-test.sh']


def tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.fail(f'{name} is not installed in the environment (requirements.lock)')
    return path


@pytest.mark.parametrize('script', SHELL_SCRIPTS)
def test_shell_script_is_shellcheck_clean(script):
    result = subprocess.run([tool('shellcheck'), script], cwd=REPO, capture_output=True,
                            text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_dockerfile_is_hadolint_clean():
    result = subprocess.run([tool('hadolint'), 'docker/Dockerfile'], cwd=REPO,
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_dockerfile_builds_on_the_official_jazzy_image_with_the_lock():
    text = (REPO / 'docker' / 'Dockerfile').read_text()
    assert text.count('FROM ros:jazzy-') == 1
    assert 'COPY requirements.lock' in text
    assert '--system-site-packages' in text
    for source in ('docker/entrypoint.sh', 'requirements.lock'):
        assert (REPO / source).is_file()


def test_the_image_keeps_the_numpy_the_apt_ros_is_built_against():
    text = (REPO / 'docker' / 'Dockerfile').read_text()
    assert 'python3-numpy' in text
    excluded = next(line for line in text.splitlines() if 'grep -vE' in line)
    assert '|numpy)==' in excluded


def test_compose_file_passes_the_serial_devices_in():
    compose = yaml.safe_load((REPO / 'docker' / 'compose.yaml').read_text())
    stand = compose['services']['stand']
    assert stand['build']['dockerfile'] == 'docker/Dockerfile'
    assert len(stand['devices']) == 2
    assert stand['network_mode'] == 'host'


def test_compose_requires_the_stand_file_and_names_no_output_folder():
    stand = yaml.safe_load((REPO / 'docker' / 'compose.yaml').read_text())['services']['stand']
    config = next(v for v in stand['volumes'] if v.endswith(':/config/stand.yaml:ro'))
    # ${VAR:?message}: compose refuses to start, with that message, when the variable is unset.
    assert config.startswith('${BACAL_STAND_CONFIG:?')
    assert any(v.endswith(':/data') for v in stand['volumes'])
    assert stand['command'] == ['run'] and '--output' not in str(stand['command'])


def test_runs_are_written_into_the_data_volume():
    text = (REPO / 'docker' / 'Dockerfile').read_text()
    assert 'VOLUME ["/data"]' in text
    workdirs = [line.split()[1] for line in text.splitlines() if line.startswith('WORKDIR ')]
    assert workdirs[-1] == '/data'
    assert text.rstrip().endswith('CMD ["run"]')


@pytest.fixture
def entrypoint(tmp_path: Path):
    """Give a runner of docker/entrypoint.sh with stub ROS, venv and workspace set-ups.

    A stub ``ros2`` on the PATH prints its arguments, so the command the entrypoint executes
    can be checked without ROS or Docker.
    """
    stub = tmp_path / 'setup.bash'
    stub.write_text('')
    script = (REPO / 'docker' / 'entrypoint.sh').read_text()
    for setup in ('/opt/ros/jazzy/setup.bash', '/opt/bacal/venv/bin/activate',
                  '/opt/bacal/ros2_ws/install/setup.bash'):
        assert f'source {setup}' in script
        script = script.replace(f'source {setup}', f'source {stub}')
    (tmp_path / 'entrypoint.sh').write_text(script)
    bin_dir = tmp_path / 'bin'
    bin_dir.mkdir()
    (bin_dir / 'ros2').write_text('#!/bin/sh\necho "ros2 $*"\n')
    (bin_dir / 'ros2').chmod(0o755)

    def run(*args: str, stand: Path) -> subprocess.CompletedProcess:
        env = {'PATH': f'{bin_dir}:/usr/bin:/bin', 'BACAL_STAND_FILE': str(stand)}
        return subprocess.run(['bash', str(tmp_path / 'entrypoint.sh'), *args], env=env,
                              capture_output=True, text=True, timeout=30)
    return run


def test_entrypoint_refuses_to_run_without_the_stand_file(entrypoint, tmp_path):
    for args in ((), ('run',), ('run', '--drive')):
        done = entrypoint(*args, stand=tmp_path / 'absent.yaml')
        assert done.returncode == 2 and done.stdout == ''
        assert done.stderr.count('\n') == 1, done.stderr
        assert done.stderr.startswith(f'bacal: no stand file at {tmp_path / "absent.yaml"}: ')
    done = entrypoint(stand=tmp_path)  # a folder, as docker makes for an absent host file
    assert done.returncode == 2


def test_entrypoint_runs_the_stand_runner_on_the_stand_file(entrypoint, tmp_path):
    stand = tmp_path / 'stand.yaml'
    stand.write_text('{}\n')
    done = entrypoint('run', '--drive', stand=stand)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ['ros2', 'run', 'bacal_bringup', 'run', '--config', str(stand),
                                   '--turntable-port', '/dev/bacal-turntable', '--accel-port',
                                   '/dev/bacal-accel', '--drive']
    assert entrypoint(stand=stand).stdout.split()[:4] == ['ros2', 'run', 'bacal_bringup', 'run']


def test_entrypoint_runs_any_other_command_as_given(entrypoint, tmp_path):
    done = entrypoint('ros2', 'run', 'bacal_bringup', 'demo', stand=tmp_path / 'absent.yaml')
    assert done.returncode == 0, done.stderr
    assert done.stdout == 'ros2 run bacal_bringup demo\n'


def test_smoke_test_checks_the_docker_contract():
    text = (REPO / 'docker' / 'smoke-test.sh').read_text()
    assert 'docker build' in text and 'docker/Dockerfile' in text
    assert 'no stand file' in text
    assert 'ros2 run bacal_bringup demo' in text and 'calibration.yaml' in text
    assert 'colcon test' in text and 'rosdep install' in text


def test_ci_runs_exactly_the_readme_test_command():
    assert 'exec ./bacal test' in (REPO / '.ci' / 'run').read_text()
    assert './bacal test' in (REPO / 'README.md').read_text()


def test_replay_through_the_front_door_fails_without_a_traceback(tmp_path):
    stand = tmp_path / 'stand.yaml'
    stand.write_text(yaml.safe_dump({'bacal_estimator': {'ros__parameters': {
        'delta_arcsec': 25.0, 'g_local_mps2': 9.8192}}}))
    result = subprocess.run(['./bacal', 'replay', str(tmp_path / 'no_such_bag'), '--params-file',
                             str(stand)], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert result.returncode == 3
    assert 'Traceback' not in result.stderr
    assert result.stderr.strip().splitlines()[-1].startswith('replay: ')
    assert 'no_such_bag' in result.stderr


def test_help_lists_the_commands():
    result = subprocess.run(['./bacal', 'help'], cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 0
    for command in ('test', 'build', 'env', 'lock'):
        assert f'\n  {command} ' in result.stdout


def test_unknown_command_fails_with_one_clear_line():
    result = subprocess.run(['./bacal', 'frobnicate'], cwd=REPO, capture_output=True,
                            text=True)
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [
        "bacal: unknown command 'frobnicate'; './bacal help' lists the commands"]
