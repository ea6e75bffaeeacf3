"""Checks of the non-Python parts: the front door, CI entry point and the docker files."""

from pathlib import Path
import shutil
import subprocess

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
SHELL_SCRIPTS = ['bacal', '.ci/run', 'docker/entrypoint.sh']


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


def test_compose_file_passes_the_serial_devices_in():
    compose = yaml.safe_load((REPO / 'docker' / 'compose.yaml').read_text())
    stand = compose['services']['stand']
    assert stand['build']['dockerfile'] == 'docker/Dockerfile'
    assert len(stand['devices']) == 2
    assert stand['network_mode'] == 'host'


def test_ci_runs_exactly_the_readme_test_command():
    assert 'exec ./bacal test' in (REPO / '.ci' / 'run').read_text()
    assert './bacal test' in (REPO / 'README.md').read_text()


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
