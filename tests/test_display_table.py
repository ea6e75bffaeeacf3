"""System test: a display-only table (``bacal-display/1``) end to end on the virtual stand.

The virtual stand plays the operator who reads the goniometer's display and types it into the
driver's port — when the table is set and when the run asks for the second reading — and types
one second reading 12″ off. The demo must calibrate within 5σ of the truth, the recording must
hold the operator's readings and the holds between them, the misread dwell must be rejected with
its reason and its position repeated, and a replay must reproduce the live estimate.
"""

import math
from pathlib import Path
import re
import subprocess
import sys

import pytest
import yaml

from bacal_core.files.calfile import read_calibration
from bacal_core.files.truth import read_truth
from bacal_core.recording.reader import Bag
from bacal_core.report.content import from_calibration, truth_rows

sys.path.insert(0, str(Path(__file__).resolve().parent))
from run_checks import assert_calibrated  # noqa: E402, I100

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
SHORT = REPO / 'ros2_ws' / 'src' / 'bacal_sim' / 'scenarios' / 'short.yaml'
DISPLAY = {'read_s': 3.0, 'resolution_arcsec': 0.4, 'tolerance_arcsec': 2.0, 'misread': [2],
           'misread_arcsec': 12.0}


def test_an_operator_read_table_calibrates_and_rejects_a_misread_dwell(tmp_path, ros_env):
    scenario = yaml.safe_load(SHORT.read_text())
    scenario['name'] = 'short-display'
    scenario['operator']['display'] = DISPLAY
    path = tmp_path / 'display.yaml'
    path.write_text(yaml.safe_dump(scenario, sort_keys=False))
    out = tmp_path / 'demo'
    env = dict(ros_env)
    env.pop('ROS_DOMAIN_ID')
    demo = subprocess.run([str(REPO / 'bacal'), 'demo', '--output', str(out), '--scenario',
                           str(path), '--speed', '30', '--timeout', '240'], env=env,
                          capture_output=True, text=True, timeout=330)
    assert_calibrated(demo.returncode, out / 'calibration.yaml', demo.stderr + demo.stdout)
    assert 'waiting for reading at' in demo.stdout

    cal = read_calibration(out / 'calibration.yaml')
    rows = truth_rows(from_calibration(cal, read_truth(out / 'truth.yaml')))
    worst = max(rows, key=lambda r: abs(r[4]))
    assert abs(worst[4]) < 5.0, f'{worst[0]} is {worst[4]:+.2f} sigma from the truth'

    with Bag(out / 'recording') as bag:
        assert 'protocol: bacal-display/1' in bag.metadata['stand_parameters']
        angles, records = [], []
        for topic, _, msg in bag.messages(['/bacal/turntable/angle',
                                           '/bacal/estimator/dwells']):
            if topic == '/bacal/turntable/angle':
                angles.append((msg.position[0], msg.velocity[0]))
            else:
                records.append(yaml.safe_load(msg.data))
    typed = [phi for phi, velocity in angles if not math.isnan(velocity)]
    assert all(velocity == 0.0 for phi, velocity in angles if not math.isnan(velocity))
    assert 32 <= len(typed) < len(angles) / 10  # two readings a position, held in between
    misread = [r for r in records if r['reason'].startswith('second reading')]
    assert misread and all(not r['accepted'] for r in misread)
    match = re.fullmatch(r'second reading (\S+) deg differs by \+1[1-3]\.\d arcsec from the '
                         r'first > second_reading_tolerance_arcsec 2', misread[0]['reason'])
    assert match, misread[0]['reason']
    # the position is repeated: the next accepted dwell is there
    repeat = next(r for r in records if r['index'] > misread[0]['index'] and r['accepted'])
    assert abs(repeat['phi_deg'] - float(match.group(1))) * 3600 < 30.0
    assert sum(r['accepted'] for r in records) == 16

    replayed = tmp_path / 'replayed.yaml'
    replay = subprocess.run([str(REPO / 'bacal'), 'replay', str(out / 'recording'), '--output',
                             str(replayed)], env=ros_env, capture_output=True, text=True,
                            timeout=120)
    assert_calibrated(replay.returncode, replayed, replay.stderr)
    other = read_calibration(replayed)
    for name in cal.names[:24]:
        assert abs(other.values[name] - cal.values[name]) <= 1e-6 * cal.sigmas[name], name
