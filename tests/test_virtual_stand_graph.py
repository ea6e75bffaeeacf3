"""The virtual stand with the graph's face node: /clock at speed, face 1 announced through it.

Here rather than beside the virtual stand: its simulated operator sets the face on the face node
of bacal_bringup, which depends on bacal_sim (a test of bacal_sim may not start it).
"""

from pathlib import Path
import sys

import numpy as np
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'ros2_ws' / 'src' / 'bacal_sim'
                       / 'test'))
from test_virtual_stand_node import _probe, _start_stand, SCENARIOS  # noqa: E402, I100

pytestmark = pytest.mark.ros


def test_clock_runs_at_speed_and_face_1_is_announced(processes, executable, tmp_path,
                                                     wait_for):
    speed = 20.0
    # the simulated operator tells the face to the graph's face node, as set_face does
    processes.start('face', [str(executable('bacal_bringup', 'face'))])
    proc = _start_stand(processes, executable, tmp_path, SCENARIOS / 'short.yaml', speed)
    wait_for(lambda: (tmp_path / 'tty' / 'accel').is_symlink() or proc.poll() is not None,
             timeout=30, what='the accel pty')
    assert proc.poll() is None, processes.log('virtual_stand')
    seen = _probe(processes, 4.0, 'clock', 'face')
    clock = np.array([(r['wall'], r['t']) for r in seen['clock']])
    assert clock.shape[0] > 100, clock.shape
    slope = np.polyfit(clock[:, 0], clock[:, 1], 1)[0]
    assert slope == pytest.approx(speed, rel=0.05), slope
    assert clock[0, 1] > 1.7e9  # stamps on the epoch, never the 'unset' zero
    assert [r['face'] for r in seen['face']] == [1], seen['face']
    truth = yaml.safe_load((tmp_path / 'truth.yaml').read_text())
    assert truth['format'] == 'bacal-truth/1' and len(truth['parameters']) == 24 + 3  # + d_*
    params = yaml.safe_load((tmp_path / 'stand.yaml').read_text())
    assert params['bacal_estimator']['ros__parameters']['delta_arcsec'] == 25.3
    assert processes.stop(proc) == 0, processes.log('virtual_stand')
    assert not (tmp_path / 'tty' / 'accel').exists()
    log = processes.log('virtual_stand')
    assert 'Traceback' not in log and 'FATAL' not in log, log
