"""System test: device faults injected by the virtual stand during one demo run.

One short demo at 30x carries, each inside its own dwell (timed from an averaging phase, so it
lands in the dwell whatever the start-up took): a link loss of the block and of the table, a
burst of corrupt accelerometer frames, dropped frames and corrupt table replies, a bump of the
table, and a hang (port open, device silent) of the block and of the table. Each dwell a fault
spoils must be rejected with the reason that names what was missing, the position retried, the
run completed and the calibration judged as any demo's; the drivers must count what they saw.
"""

import os
from pathlib import Path
import re
import subprocess
import sys

import numpy as np
import pytest
import yaml

from bacal_core.recording.reader import Bag

sys.path.insert(0, str(Path(__file__).resolve().parent))
from run_checks import assert_calibrated  # noqa: E402, I100

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
SPEED = 30.0
EPOCH = 1.7e9  # the virtual stand's /clock at t = 0
ACCEL_GONE = r'accelerometer windows cover|too few accelerometer windows'
TABLE_GONE = r'table readings missing for'
#: On a loaded machine a stalled driver also loses data now and then: a dwell a fault spoils
#: may be rejected for the other stream first, but always for missing data.
DATA_GONE = f'{ACCEL_GONE}|{TABLE_GONE}'
FAULTS = [
    {'kind': 'link_drop', 'device': 'accel', 'averaging': 2, 'at_s': 10.0, 'duration_s': 20.0},
    {'kind': 'link_drop', 'device': 'turntable', 'averaging': 3, 'at_s': 10.0,
     'duration_s': 20.0},
    {'kind': 'corrupt_bytes', 'device': 'accel', 'averaging': 4, 'at_s': 5.0, 'count': 5},
    {'kind': 'drop_frames', 'device': 'accel', 'averaging': 4, 'at_s': 15.0, 'count': 7},
    {'kind': 'corrupt_bytes', 'device': 'turntable', 'averaging': 4, 'at_s': 25.0, 'count': 2},
    {'kind': 'bump', 'device': 'turntable', 'averaging': 5, 'at_s': 10.0, 'duration_s': 5.0,
     'amplitude_arcsec': 60.0, 'residual_arcsec': 2.0},
    # 75 s: 2.5 s of wall time, longer than the block's silence_timeout_s (1 s) and a
    # diagnostics period (1 s)
    {'kind': 'hang', 'device': 'accel', 'averaging': 7, 'at_s': 10.0, 'duration_s': 75.0},
    {'kind': 'hang', 'device': 'turntable', 'averaging': 10, 'at_s': 10.0, 'duration_s': 75.0},
]


@pytest.fixture(scope='module')
def run(tmp_path_factory, ros_env_module):
    tmp = tmp_path_factory.mktemp('faults')
    data = yaml.safe_load((REPO / 'ros2_ws/src/bacal_sim/scenarios/short.yaml').read_text())
    data['name'] = 'short-with-device-faults'
    data['faults'] = FAULTS
    scenario = tmp / 'faults.yaml'
    scenario.write_text(yaml.safe_dump(data, sort_keys=False))
    out = tmp / 'demo'
    proc = subprocess.run([str(REPO / 'bacal'), 'demo', '--output', str(out), '--scenario',
                           str(scenario), '--speed', str(SPEED), '--timeout', '400'],
                          env=ros_env_module, capture_output=True, text=True, timeout=600)
    truth = yaml.safe_load((out / 'truth.yaml').read_text())
    dwells, diags, windows = [], {}, []
    with Bag(out / 'recording') as bag:
        for topic, _, msg in bag.messages(['/bacal/estimator/dwells', '/diagnostics',
                                           '/bacal/accel/specific_force']):
            if topic == '/bacal/accel/specific_force':
                a = msg.linear_acceleration
                windows.append((msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec - EPOCH,
                                a.x, a.y, a.z))
            elif topic == '/diagnostics':
                for st in msg.status:
                    t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec - EPOCH
                    diags.setdefault(st.name.split(':')[0], []).append(
                        (t, st.level, st.message, {kv.key: kv.value for kv in st.values}))
            else:
                dwells.append(yaml.safe_load(msg.data))
    return {'proc': proc, 'out': out, 'truth': truth, 'dwells': dwells, 'diags': diags,
            'windows': np.array(windows)}


@pytest.fixture(scope='module')
def ros_env_module():
    # the module's one demo leases a free domain itself
    env = dict(os.environ)
    env.pop('ROS_DOMAIN_ID', None)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return env


def _applied(run, kind, device):
    """Return (start, end) [s of simulated time] of the applied fault."""
    log = [e for e in run['truth']['fault_log'] if (e['kind'], e['device']) == (kind, device)]
    assert log, run['truth']['fault_log']
    start = log[0]['at_s']
    end = log[1]['at_s'] if len(log) > 1 else start
    return start, end


def _averaged_until(dwell) -> float:
    """Return when the dwell's averaging ended [s of /clock]: at the motion that rejected it.

    Stamps come from /clock, which steps in fractions of a second of simulated time at 30x, so a
    motion caused by a fault may carry a stamp up to one step before the fault log's time: the
    end is taken one second later.
    """
    moved = re.match(r'table moved at t=([0-9.]+) s', dwell['reason'])
    return float(moved.group(1)) + 1.0 if moved else dwell['t_end']


def _spoiled(run, start, end):
    """Return the dwell records whose averaging interval overlaps [start, end]."""
    return [d for d in run['dwells']
            if d['t_start'] - EPOCH <= end and _averaged_until(d) - EPOCH >= start]


def test_the_run_completes_with_every_position_once(run):
    proc = run['proc']
    assert_calibrated(proc.returncode, run['out'] / 'calibration.yaml',
                      proc.stderr + proc.stdout)
    accepted = [d['plan_index'] for d in run['dwells'] if d['accepted']]
    # positions are done in plan order: a rejected dwell was retried before the next position
    assert accepted == list(range(16)), accepted
    cal = yaml.safe_load((run['out'] / 'calibration.yaml').read_text())
    rejected = [d for d in run['dwells'] if not d['accepted']]
    assert cal['provenance']['dwells_rejected'] == len(rejected)


@pytest.mark.parametrize('device, reason', [('accel', ACCEL_GONE), ('turntable', TABLE_GONE)])
def test_a_link_lost_in_a_dwell_rejects_it_and_the_driver_reconnects(run, device, reason):
    start, end = _applied(run, 'link_drop', device)
    spoiled = _spoiled(run, start, end)
    assert spoiled and not any(d['accepted'] for d in spoiled), spoiled
    assert all(re.search(DATA_GONE, d['reason']) for d in spoiled), spoiled
    assert any(re.search(reason, d['reason']) for d in spoiled), spoiled
    name = {'accel': 'accel_driver', 'turntable': 'turntable_driver'}[device]
    values = run['diags'][name][-1][3]
    drops, connects = (('link_losses', 'connects') if device == 'accel'
                       else ('link_drops', 'connects'))
    assert int(values[drops]) >= 1 and int(values[connects]) >= 2, values
    # back up (connected) within 10 s of wall time after the link came back
    back = [t for t, level, message, v in run['diags'][name]
            if t > end and level == 0]
    assert back and back[0] - end < 10.0 * SPEED, (end, back[:1])


def test_corrupt_and_dropped_data_are_counted_never_published(run):
    start, _ = _applied(run, 'corrupt_bytes', 'accel')
    stand = run['diags']['virtual_stand'][-1][3]
    assert stand['frames_corrupted_fault'] == '5' and stand['frames_dropped_fault'] == '7'
    assert stand['turntable_corrupted_replies'] == '2'
    accel = run['diags']['accel_driver'][-1][3]
    # the pty of a loaded machine may lose more: at least the injected ones are counted
    assert int(accel['frames_corrupt']) >= 5 and int(accel['frames_dropped']) >= 7 + 5
    assert int(accel['windows_dropped_gap']) >= 2
    table = run['diags']['turntable_driver'][-1][3]
    assert int(table['errors_reply']) >= 2, table
    # what was published over the dwell is clean: the table is still, the windows scatter by
    # about 10 ug, and one frame with its flipped byte would move a window by some 600 ug
    spoiled = _spoiled(run, start, start + 20.0)
    assert len(spoiled) == 1, spoiled
    w = run['windows']
    inside = w[(w[:, 0] >= spoiled[0]['t_start'] - EPOCH)
               & (w[:, 0] <= spoiled[0]['t_end'] - EPOCH), 1:]
    assert inside.shape[0] >= 20, inside.shape
    worst_ug = np.max(np.abs(inside - np.median(inside, axis=0))) / 9.80665e-6
    assert worst_ug < 100.0, worst_ug
    for d in spoiled:
        if not d['accepted']:
            assert re.search(DATA_GONE, d['reason']), d['reason']


def test_a_bump_rejects_the_dwell_as_moved_and_it_is_repeated(run):
    start, _ = _applied(run, 'bump', 'turntable')
    spoiled = _spoiled(run, start, start)
    assert len(spoiled) == 1 and not spoiled[0]['accepted'], spoiled
    assert spoiled[0]['reason'].startswith('table moved at t='), spoiled[0]['reason']
    later = [d for d in run['dwells'] if d['index'] > spoiled[0]['index'] and d['accepted']]
    before = [d for d in run['dwells'] if d['index'] < spoiled[0]['index'] and d['accepted']]
    assert later[0]['plan_index'] == before[-1]['plan_index'] + 1  # the same position again


@pytest.mark.parametrize('device, reason, name, message', [
    ('accel', ACCEL_GONE, 'accel_driver', 'block silent'),
    ('turntable', TABLE_GONE, 'turntable_driver', 'link down: timeout')])
def test_a_hung_device_is_reported_within_seconds_and_recovers(
        run, device, reason, name, message):
    start, end = _applied(run, 'hang', device)
    spoiled = _spoiled(run, start, end)
    assert spoiled and not any(d['accepted'] for d in spoiled), spoiled
    assert all(re.search(DATA_GONE, d['reason']) for d in spoiled), spoiled
    assert any(re.search(reason, d['reason']) for d in spoiled), spoiled
    reported = [t for t, level, text, _ in run['diags'][name]
                if t >= start and level == 2 and text.startswith(message)]
    assert reported, [(t, text) for t, _, text, _ in run['diags'][name] if t >= start][:5]
    assert reported[0] - start < 4.0 * SPEED  # within 4 s of wall time
    back = [t for t, level, _, _ in run['diags'][name] if t > end and level == 0]
    assert back and back[0] - end < 12.0 * SPEED, (end, back[:1])
    log = (run['out'] / 'logs' / f'{device}.log').read_text()
    assert ('the block is silent' if device == 'accel' else 'turntable link dropped (timeout'
            ) in log
