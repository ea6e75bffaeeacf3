"""Tests of the /clock watchdog (states, transitions on a simulated wall clock) and its status."""

from dataclasses import replace
import math

import pytest
import yaml

from bacal_core.run.clockwatch import ClockEvent, ClockWatch
from bacal_core.run.status import RunStatus, StatusError

S = 1_000_000_000


def feed(watch: ClockWatch, readings: list[tuple[float, float]]) -> list[tuple[float, ClockEvent]]:
    """Feed (clock_s, wall_s) readings; return each event with the wall time it came at."""
    out = []
    for clock_s, wall_s in readings:
        out += [(wall_s, e) for e in watch.update(int(round(clock_s * S)), wall_s)]
    return out


def test_waits_for_the_first_clock_value_without_reporting_a_stall():
    watch = ClockWatch(3.0)
    assert feed(watch, [(0.0, w) for w in range(20)]) == []
    assert watch.state == 'waiting'
    assert watch.waiting_s(19.0) == 19.0
    assert watch.stalled_s(19.0) == 0.0


def test_a_running_clock_is_never_stalled():
    watch = ClockWatch(3.0)
    # 10x sim speed read every 0.5 wall s for 100 wall s
    events = feed(watch, [(100.0 + 5.0 * k, 0.5 * k) for k in range(200)])
    assert events == []
    assert watch.state == 'running'
    assert watch.stalls == 0
    assert watch.waiting_s(100.0) == 0.0


def test_a_stall_is_reported_once_at_the_threshold_and_cleared_on_resume():
    watch = ClockWatch(3.0)
    readings = [(10.0 + 0.5 * k, 0.5 * k) for k in range(10)]  # advancing to wall 4.5
    readings += [(14.5, 4.5 + 0.5 * k) for k in range(1, 17)]  # stuck for wall 5 .. 12.5
    readings += [(14.6, 13.0), (15.1, 13.5)]  # resumes
    events = feed(watch, readings)
    assert [e.state for _, e in events] == ['stalled', 'running']
    (t_stall, stall), (t_resume, resume) = events
    assert t_stall == 7.5  # first reading >= 3 wall s after the last advance at 4.5
    assert stall.wall_s == 3.0 and stall.clock_s == 14.5
    assert t_resume == 13.0
    assert resume.wall_s == 8.5 and math.isclose(resume.clock_s, 14.6)
    assert watch.state == 'running' and watch.stalls == 1


def test_the_stall_grows_while_it_lasts_and_counts_each_stall():
    watch = ClockWatch(2.0)
    feed(watch, [(1.0, 0.0), (2.0, 1.0)])
    feed(watch, [(2.0, 3.5)])
    assert watch.state == 'stalled'
    assert watch.stalled_s(11.0) == 10.0
    feed(watch, [(3.0, 12.0), (3.0, 13.0), (3.0, 14.5), (4.0, 15.0)])
    assert watch.stalls == 2
    assert watch.state == 'running'


def test_a_clock_going_back_counts_as_not_advancing():
    watch = ClockWatch(1.0)
    events = feed(watch, [(5.0, 0.0), (4.0, 0.5), (4.5, 1.0)])
    assert [e.state for _, e in events] == ['stalled']


@pytest.mark.parametrize('bad', [0.0, -1.0, math.nan, math.inf])
def test_a_bad_threshold_is_refused_naming_it(bad):
    with pytest.raises(ValueError, match='clock stall threshold'):
        ClockWatch(bad)


def test_the_run_status_carries_a_stall_and_drops_the_key_when_cleared():
    base = RunStatus(state='averaging', face=1, face_request=1, done={1: 3, 2: 0},
                     total={1: 14, 2: 14}, estimates=0)
    stalled = replace(base, clock_stalled_s=4.25)
    doc = yaml.safe_load(stalled.to_yaml())
    assert doc['clock_stalled_s'] == 4.25
    assert RunStatus.parse(stalled.to_yaml()) == stalled
    assert 'clock_stalled_s' not in yaml.safe_load(base.to_yaml())
    with pytest.raises(StatusError, match='clock_stalled_s: expected a number'):
        RunStatus.parse(stalled.to_yaml().replace('4.25', "'long'"))
