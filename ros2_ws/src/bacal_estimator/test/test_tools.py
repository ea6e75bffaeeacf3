"""Tests of the ``ros2 run bacal_estimator replay|report|design`` entry points (installed)."""

import subprocess

import yaml


def test_installed_executable(executable):
    done = subprocess.run([str(executable('bacal_estimator', 'design')), '--step-deg', '45'],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert 'plan thesis: 12 positions' in done.stdout


def test_the_installed_command_fails_without_a_traceback(executable, tmp_path):
    missing = tmp_path / 'no_such_bag'
    stand = tmp_path / 'stand.yaml'
    stand.write_text(yaml.safe_dump({'bacal_estimator': {'ros__parameters': {
        'delta_arcsec': 25.0, 'g_local_mps2': 9.8192}}}))
    result = subprocess.run([str(executable('bacal_estimator', 'replay')), str(missing),
                             '--params-file', str(stand)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 3
    assert 'Traceback' not in result.stderr
    assert result.stderr.strip().splitlines()[-1].startswith('replay: ')
    assert 'no_such_bag' in result.stderr
