"""System test: the simulated clock stalls in the middle of a demo run.

The virtual stand's ``clock_stall`` fault pauses the whole stand (no ``/clock``, no frames, no
replies) for 8 wall seconds inside the second dwell, then goes on from the same simulated time.
The estimator runs on sim time, so its own timers stop too; its steady-clock watchdog
(`bacal_core.run.clockwatch`) must log the stall within a few wall seconds, report it on
``/diagnostics`` and in the run status, clear both when ``/clock`` resumes, and the run must
complete and be judged as any demo's. The two pure pieces (the scenario fault and the stand
handing the stall to its node) are tested first, without ROS.
"""

import os
from pathlib import Path
import re
import subprocess
import sys

import pytest
import yaml

from bacal_core.recording.reader import Bag
from bacal_core.run.status import RunStatus
from bacal_sim.scenario import parse_scenario, ScenarioError
from bacal_sim.stand import VirtualStand

sys.path.insert(0, str(Path(__file__).resolve().parent))
from run_checks import assert_calibrated  # noqa: E402, I100

REPO = Path(__file__).resolve().parents[1]
SHORT = REPO / 'ros2_ws/src/bacal_sim/scenarios/short.yaml'
SPEED = 30.0
STALL_WALL_S = 8.0
THRESHOLD_S = 3.0  # clock_stall_s of the shipped stand file
#: How soon after the stall starts it must be logged: the threshold, a watchdog period
#: (0.75 s) and the slack of a loaded machine.
DETECT_WITHIN_S = 5.0
STALL = {'kind': 'clock_stall', 'averaging': 2, 'at_s': 10.0, 'duration_s': STALL_WALL_S}
#: A ROS console line: ``[LEVEL] [wall time] [node]: message``.
LOG_LINE = re.compile(r'\[(\w+)\] \[(\d+\.\d+)\] \[([^\]]+)\]: (.*)')


def _scenario(faults):
    data = yaml.safe_load(SHORT.read_text())
    data['name'] = 'short-with-clock-stall'
    data['faults'] = faults
    return data


def test_a_clock_stall_is_parsed_with_its_wall_duration_and_no_device():
    (fault,) = parse_scenario(_scenario([STALL])).faults
    assert (fault.kind, fault.device, fault.duration_s, fault.averaging) == (
        'clock_stall', '', STALL_WALL_S, 2)
    with pytest.raises(ScenarioError, match=r'faults\[0\].device: a clock_stall pauses the '
                                            r'whole stand, give no device \(got .accel.\)'):
        parse_scenario(_scenario([{**STALL, 'device': 'accel'}]))
    with pytest.raises(ScenarioError, match=r'faults\[0\].duration_s'):
        parse_scenario(_scenario([{**STALL, 'duration_s': 0.0}]))


def test_the_stand_hands_a_due_stall_to_its_node_once_and_logs_it():
    stall = {'kind': 'clock_stall', 'at_s': 5.0, 'duration_s': 2.5}
    stand = VirtualStand(parse_scenario(_scenario([stall])), seed=3)
    stand.start()
    stand.advance(4.9)
    assert stand.clock_stalls == []
    stand.advance(5.1)
    assert stand.clock_stalls == [2.5]
    assert [(e['kind'], e['at_s']) for e in stand.fault_log] == [('clock_stall', 5.0)]
    stand.clock_stalls.clear()
    stand.advance(50.0)
    assert stand.clock_stalls == []


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('clock')
    scenario = tmp / 'clock.yaml'
    scenario.write_text(yaml.safe_dump(_scenario([STALL]), sort_keys=False))
    out = tmp / 'demo'
    env = dict(os.environ)  # the demo leases a free domain itself
    env.pop('ROS_DOMAIN_ID', None)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    proc = subprocess.run([str(REPO / 'bacal'), 'demo', '--output', str(out), '--scenario',
                           str(scenario), '--speed', str(SPEED), '--timeout', '300'],
                          env=env, capture_output=True, text=True, timeout=420)
    statuses, clock_diags = [], []
    with Bag(out / 'recording') as bag:
        for topic, _, msg in bag.messages(['/bacal/run/status', '/diagnostics']):
            if topic == '/bacal/run/status':
                statuses.append(RunStatus.parse(msg.data))
                continue
            clock_diags += [(st.level, st.message, {kv.key: kv.value for kv in st.values})
                            for st in msg.status if st.name == 'bacal_estimator: clock']
    return {'proc': proc, 'out': out, 'statuses': statuses, 'clock_diags': clock_diags,
            'truth': yaml.safe_load((out / 'truth.yaml').read_text())}


def _seconds(pattern, text):
    """Return the number the one group of ``pattern`` finds in ``text``."""
    found = re.search(pattern, text)
    assert found, (pattern, text)
    return float(found[1])


def _log(run, name):
    """Return (level, wall time [s], message) of each console line of a process's log."""
    text = (run['out'] / 'logs' / f'{name}.log').read_text()
    return [(m[1], float(m[2]), m[4]) for m in map(LOG_LINE.search, text.splitlines()) if m]


@pytest.mark.ros
@pytest.mark.slow
def test_the_run_completes_through_the_stall(run):
    proc = run['proc']
    assert_calibrated(proc.returncode, run['out'] / 'calibration.yaml',
                      proc.stderr + proc.stdout)
    (applied,) = [e for e in run['truth']['fault_log'] if e['kind'] == 'clock_stall']
    assert applied['phase'] == 'start'


@pytest.mark.ros
@pytest.mark.slow
def test_the_stall_is_logged_within_seconds_of_wall_time_and_cleared(run):
    (paused,) = [t for _, t, text in _log(run, 'virtual_stand')
                 if text.startswith('clock_stall fault: the stand and /clock pause')]
    estimator = _log(run, 'estimator')
    stalled = [(t, text) for level, t, text in estimator
               if level == 'WARN' and text.startswith('/clock has not advanced for')]
    resumed = [(t, text) for level, t, text in estimator
               if text.startswith('/clock advancing again after')]
    assert len(stalled) == 1 and len(resumed) == 1, estimator[-20:]
    detected = stalled[0][0] - paused
    print(f'clock stall of {STALL_WALL_S:g} wall s logged {detected:.2f} wall s after it '
          f'began; cleared {resumed[0][0] - paused:.2f} s after: {resumed[0][1]}')
    assert THRESHOLD_S <= detected + 0.05 and detected < DETECT_WITHIN_S, (paused, stalled)
    assert STALL_WALL_S - 0.5 < resumed[0][0] - paused < STALL_WALL_S + DETECT_WITHIN_S
    stalled_for = _seconds(r'after ([0-9.]+) wall s', resumed[0][1])
    assert STALL_WALL_S - 1.0 < stalled_for < STALL_WALL_S + 1.0
    throttled = [t for level, t, text in estimator if text.startswith('/clock stalled: not')]
    assert throttled and all(paused < t < resumed[0][0] for t in throttled)


@pytest.mark.ros
@pytest.mark.slow
def test_diagnostics_and_the_run_status_report_the_stall_and_clear_it(run):
    levels = [(level, message) for level, message, _ in run['clock_diags']]
    warn = [m for level, m in levels if level == 1]
    assert warn and all(m.startswith('/clock has not advanced for') for m in warn), levels
    seconds = [_seconds(r'for ([0-9.]+) wall s', m) for m in warn]
    assert seconds == sorted(seconds) and THRESHOLD_S <= seconds[0] < DETECT_WITHIN_S
    assert max(seconds) > STALL_WALL_S - 2.0, seconds
    assert levels[-1][0] == 0 and levels[-1][1].startswith('running again after'), levels[-3:]
    stalled = [s.clock_stalled_s for s in run['statuses'] if s.clock_stalled_s is not None]
    assert stalled and stalled == sorted(stalled) and stalled[0] >= THRESHOLD_S, stalled
    after = run['statuses'][[s.clock_stalled_s is not None for s in run['statuses']].index(True):]
    cleared = [s for s in after if s.clock_stalled_s is None]
    assert cleared and cleared[-1].state == 'complete', [s.state for s in after][-5:]
