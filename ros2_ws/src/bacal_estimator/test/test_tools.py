"""Tests of the ``ros2 run bacal_estimator replay|report|design`` entry points (installed)."""

import subprocess


def test_installed_executable(executable):
    done = subprocess.run([str(executable('bacal_estimator', 'design')), '--step-deg', '45'],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert 'plan thesis: 12 positions' in done.stdout
