"""Run logic: dwell detection, rejection, face tracking, plan progress, order independence."""

import math
from pathlib import Path
import re
import sys

import numpy as np
import numpy.testing as npt
import pytest

from bacal_core.run.logic import DwellClosed, FaceChanged, InputRejected, PlanComplete, RunLogic
from bacal_core.run.plan import angle_difference, Plan, PlanError, PlanProgress
from bacal_core.run.settings import RunSettings, RunSettingsError

sys.path.insert(0, str(Path(__file__).resolve().parent))
from run_streams import ARCSEC, feed, held_run, NS, Streams  # noqa: E402, I100

SETTINGS = RunSettings(settle_s=5.0, dwell_s=20.0, min_windows=10, reorder_horizon_s=1.0,
                       still_tolerance_arcsec=5.0, still_velocity_arcsec_s=10.0,
                       max_angle_gap_s=1.0)
SMALL_PLAN = Plan.build('thesis', step_deg=45.0, half_range_deg=45.0)


def closed(events):
    return [e.record for e in events if isinstance(e, DwellClosed)]


def one_dwell_run(seed=1, **kw):
    s = Streams(seed=seed, **kw)
    s.set_face(1)
    s.move_to(45.0)
    s.hold(30.0)
    s.move_to(0.0)
    s.hold(3.0)
    return s


def test_a_dwell_has_the_mean_angle_and_output_of_the_windows_inside_its_interval():
    s = one_dwell_run()
    logic = RunLogic(SETTINGS, SMALL_PLAN)
    records = closed(feed(logic, s.events()))
    assert len(records) == 1
    rec = records[0]
    assert rec.accepted, rec.reason
    still_from = next(t for t, phi, vel in s.angle
                      if abs(phi - math.radians(45)) < 5 * ARCSEC and abs(vel) < 10 * ARCSEC)
    t_a, t_b = still_from + 5 * NS, still_from + 25 * NS
    previous = [0] + [t for t, _, _ in s.accel[:-1]]
    inside = [(t0, t1, y) for t0, (t1, y, _) in zip(previous, s.accel) if t0 >= t_a and t1 <= t_b]
    w0, w1 = inside[0][0], inside[-1][1]
    npt.assert_array_equal(rec.y, np.mean([y for _, _, y in inside], axis=0))
    phis = [phi for t, phi, _ in s.angle if w0 <= t <= w1]
    assert rec.phi == np.mean(phis)
    assert rec.n_windows == len(inside) >= 38
    assert rec.n_angles == len(phis)
    assert (rec.t_start, rec.t_end) == (w0 / NS, w1 / NS)
    assert abs(rec.phi - math.radians(45.0)) < 0.1 * ARCSEC
    assert rec.plan_index == SMALL_PLAN.positions.index(
        next(p for p in SMALL_PLAN.positions if p.face == 1 and abs(p.phi_deg - 45) < 1e-9))
    dwell = rec.to_dwell()
    assert dwell.face == 1 and dwell.n_samples == rec.n_windows


def test_dwell_covariance_is_the_scatter_of_the_windows_with_the_reported_correlation():
    s = one_dwell_run(seed=3)
    rec = closed(feed(RunLogic(SETTINGS, SMALL_PLAN), s.events()))[0]
    t0, t1 = round(rec.t_start * NS), round(rec.t_end * NS)
    ys = np.array([y for t, y, _ in s.accel if t0 < t <= t1])
    assert len(ys) == rec.n_windows
    npt.assert_allclose(np.diag(rec.cov), ys.var(axis=0, ddof=1) / rec.n_windows, rtol=1e-12)
    reported = s.sigma_y ** 2 / rec.n_windows
    npt.assert_allclose(np.diag(rec.cov), reported * np.array(rec.variance_ratio), rtol=1e-12)
    # The streams report no correlation between the channels: none is made up.
    npt.assert_array_equal(rec.cov - np.diag(np.diag(rec.cov)), np.zeros((3, 3)))


def test_dwell_errors_follow_their_covariance_over_many_seeds():
    chi2_values = []
    for seed in range(40):
        s = one_dwell_run(seed=seed)
        rec = closed(feed(RunLogic(SETTINGS, SMALL_PLAN), s.events()))[0]
        err = rec.y - s.y_of(math.radians(45.0))
        chi2_values.append(float(err @ np.linalg.solve(rec.cov, err)))
    # chi2(3) has mean 3 (a scatter of ~40 windows makes it slightly heavier-tailed, mean
    # 3 (n - 1) / (n - 3) = 3.2); the 40-seed mean has a standard error of about 0.4.
    assert 2.2 < np.mean(chi2_values) < 4.4


def test_a_table_moving_during_averaging_rejects_the_dwell_with_the_reason():
    s = Streams(seed=2)
    s.set_face(1)
    s.move_to(45.0)
    s.hold(12.0)
    s.phi += 20 * ARCSEC
    s.hold(30.0)
    logic = RunLogic(SETTINGS, SMALL_PLAN)
    records = closed(feed(logic, s.events()))
    assert not records[0].accepted
    assert records[0].reason.startswith('table moved at t=')
    assert re.search(r'is \+(19|20)\.\d arcsec from the dwell angle', records[0].reason)
    # after the move the table settles again and a good dwell follows
    assert records[1].accepted
    assert logic.status().rejected == 1
    assert logic.status().last_dwell == {'index': 1, 'face': 1, 'accepted': True,
                                         'reason': ''}


def test_motion_during_settling_only_restarts_the_settling():
    s = Streams(seed=2)
    s.set_face(1)
    s.move_to(45.0)
    s.hold(3.0)
    s.phi += 20 * ARCSEC
    s.hold(30.0)
    records = closed(feed(RunLogic(SETTINGS, SMALL_PLAN), s.events()))
    assert [r.accepted for r in records] == [True]


def test_window_variance_out_of_family_is_rejected_naming_the_channel():
    s = Streams(seed=4)
    s.set_face(1)
    s.move_to(45.0)
    s.hold(30.0, sigma_scale=3.0)
    s.move_to(0.0)
    s.hold(2.0)
    records = closed(feed(RunLogic(SETTINGS, SMALL_PLAN), s.events()))
    with pytest.raises(ValueError, match='rejected'):
        records[0].to_dwell()
    assert not records[0].accepted
    assert 'window variance out of family: channel x scatter/reported' in records[0].reason


def test_data_while_face_is_zero_or_unknown_are_never_used():
    s = Streams(seed=5)
    s.move_to(45.0)
    s.hold(30.0)             # face unknown
    s.set_face(0)
    s.move_to(0.0)
    s.hold(30.0)             # face 0
    logic = RunLogic(SETTINGS, SMALL_PLAN)
    events = feed(logic, s.events())
    assert closed(events) == []
    assert logic.state() == 'no_face'
    assert [e.face for e in events if isinstance(e, FaceChanged)] == []


def test_a_face_change_during_a_dwell_rejects_it():
    s = Streams(seed=6)
    s.set_face(1)
    s.move_to(45.0)
    s.hold(15.0)
    s.set_face(0)
    s.hold(30.0)
    events = feed(RunLogic(SETTINGS, SMALL_PLAN), s.events())
    records = closed(events)
    assert len(records) == 1
    assert records[0].reason == 'face changed from 1 to 0 during the dwell'
    changes = [(e.previous, e.face) for e in events if isinstance(e, FaceChanged)]
    assert changes == [(0, 1), (1, 0)]


@pytest.mark.parametrize('order', ['accel_late', 'angle_late'])
def test_the_arrival_order_between_topics_does_not_change_the_dwells(order):
    s = Streams(seed=7)
    s.set_face(1)
    for deg in (45.0, 0.0, -45.0):
        s.move_to(deg)
        s.hold(27.0)
    s.hold(3.0)
    reference = closed(feed(RunLogic(SETTINGS, SMALL_PLAN), s.events('stamp')))
    other = closed(feed(RunLogic(SETTINGS, SMALL_PLAN), s.events(order)))
    assert len(reference) == 3
    assert [r.to_dict() for r in other] == [r.to_dict() for r in reference]


def test_a_message_later_than_the_reorder_horizon_is_rejected_and_counted():
    logic = RunLogic(SETTINGS, SMALL_PLAN)
    logic.add_angle(10 * NS, 0.0)
    logic.add_accel(10 * NS, [0, 0, 9.8], np.eye(3) * 1e-10)
    logic.add_angle(12 * NS, 0.0)
    logic.add_accel(12 * NS, [0, 0, 9.8], np.eye(3) * 1e-10)
    late = logic.add_angle(5 * NS, 0.0)
    assert len(late) == 1 and isinstance(late[0], InputRejected)
    assert 'older than the processed time 10.000000000 s' in late[0].reason
    assert logic.counters['rejected angle inputs'] == 1


@pytest.mark.parametrize('call,match', [
    (lambda lg: lg.add_angle(0, math.nan), r'table reading phi=nan is not finite'),
    (lambda lg: lg.add_accel(0, [0, math.inf, 1], np.eye(3)), r'window mean y=\[0.0, inf'),
    (lambda lg: lg.add_accel(0, [0, 0, 1], np.full(9, -1.0)), r'diagonal \[-1.0, -1.0, -1.0\]'),
    (lambda lg: lg.add_accel(0, [0, 0, 1], np.ones(4)), r'is not a finite 3x3 matrix'),
    (lambda lg: lg.add_face(0, 3), r'face=3 is not 0, 1 or 2'),
])
def test_bad_inputs_are_rejected_with_the_value(call, match):
    events = call(RunLogic(SETTINGS, SMALL_PLAN))
    assert len(events) == 1 and isinstance(events[0], InputRejected)
    assert re.search(match, events[0].reason), events[0].reason


@pytest.mark.parametrize('kwargs,match', [
    ({'dwell_s': 0.0}, r'dwell_s must be a finite number > 0, got 0.0'),
    ({'settle_s': -1.0}, r'settle_s must be a finite number >= 0, got -1.0'),
    ({'min_windows': 1}, r'min_windows must be an integer >= 2, got 1'),
    ({'min_coverage': 1.5}, r'min_coverage must be in \(0, 1\], got 1.5'),
    ({'variance_alpha': 0.0}, r'variance_alpha must be in \(0, 1\), got 0.0'),
    ({'still_tolerance_arcsec': math.nan}, r'still_tolerance_arcsec must be a finite'),
])
def test_run_settings_validation_names_the_setting(kwargs, match):
    with pytest.raises(RunSettingsError, match=match):
        RunSettings(**kwargs)


def test_thesis_plan_is_14_positions_per_face_in_15_degree_steps():
    plan = Plan.build()
    assert plan.name == 'thesis'
    per_face = [p.phi_deg for p in plan.positions if p.face == 1]
    npt.assert_allclose(per_face, [-45, -30, -15, 0, 15, 30, 45, 135, 150, 165, 180, 195, 210,
                                   225], atol=1e-12)
    assert [p.face for p in plan.positions] == [1] * 14 + [2] * 14


def test_time_symmetric_plan_visits_every_angle_twice_symmetrically():
    plan = Plan.build('time_symmetric')
    per_face = [round(p.phi_deg) for p in plan.positions if p.face == 2]
    assert len(per_face) == 28
    assert per_face == per_face[::-1]
    assert per_face[:7] == [-45, -30, -15, 0, 15, 30, 45]
    assert per_face[7:14] == [135, 150, 165, 180, 195, 210, 225]


@pytest.mark.parametrize('kwargs,match', [
    ({'name': 'spiral'}, r"plan name 'spiral' is unknown; use one of thesis, time_symmetric"),
    ({'step_deg': 0.0}, r'step_deg must be > 0, got 0.0'),
    ({'step_deg': 20.0}, r'half_range_deg=45 is not a whole number of step_deg=20 steps'),
    ({'half_range_deg': 100.0}, r'half_range_deg must be in \(0, 90\], got 100.0'),
])
def test_plan_errors_name_the_argument(kwargs, match):
    with pytest.raises(PlanError, match=match):
        Plan.build(**kwargs)


def test_progress_what_next_and_face_request():
    progress = PlanProgress(SMALL_PLAN, math.radians(1.0))
    assert progress.face_request(0) == 1
    assert progress.next_position(1).phi_deg == pytest.approx(-45.0)
    i = progress.match(1, math.radians(0.5))
    assert SMALL_PLAN.positions[i].phi_deg == pytest.approx(0.0)
    assert progress.match(1, math.radians(2.0)) is None
    assert progress.match(2, math.radians(-180.0)) == 10   # 180 deg on face 2, wrapped
    for i, p in enumerate(SMALL_PLAN.positions):
        if p.face == 1:
            progress.mark(i)
    assert progress.face_complete(1) and not progress.complete
    assert progress.face_request(1) == 2 and progress.next_position(1) is None
    assert angle_difference(math.radians(350), math.radians(10)) == pytest.approx(
        math.radians(-20))


def full_small_run(seed=8, plan=SMALL_PLAN):
    return held_run(seed, plan, 26.0)


def test_status_and_trigger_when_both_faces_are_complete():
    s = full_small_run()
    logic = RunLogic(SETTINGS, SMALL_PLAN)
    events = feed(logic, s.events(), flush=False)
    records = closed(events)
    assert len(records) == 12 and all(r.accepted for r in records)
    complete = [e for e in events if isinstance(e, PlanComplete)]
    assert len(complete) == 1 and complete[0].n_dwells == 12
    assert complete[0].t == pytest.approx(records[-1].t_end, abs=1.0)
    status = logic.status()
    assert status.state == 'complete'
    assert status.done == {1: 6, 2: 6}
    assert status.face_request == 0
    assert math.isnan(logic.next_angle())
    assert [d.face for d in logic.dwells()] == [1] * 6 + [2] * 6


def test_status_mid_run_tells_the_operator_the_next_angle_and_countdown():
    s = Streams(seed=9)
    s.set_face(1)
    s.move_to(-45.0)
    s.hold(15.0)
    logic = RunLogic(SETTINGS, SMALL_PLAN)
    feed(logic, s.events(), flush=False)
    status = logic.status()
    assert status.state == 'averaging'
    assert status.next_angle_deg == pytest.approx(-45.0)
    assert 0.0 < status.dwell_countdown_s < 20.0
    assert status.total == {1: 6, 2: 6}
    s.hold(15.0)
    s.move_to(0.0)
    logic = RunLogic(SETTINGS, SMALL_PLAN)
    feed(logic, s.events(), flush=False)
    assert logic.status().next_angle_deg == pytest.approx(0.0)
    assert logic.status().done == {1: 1, 2: 0}


def test_time_symmetric_turning_point_is_averaged_twice_without_moving():
    plan = Plan.build('time_symmetric', step_deg=45.0, half_range_deg=45.0)
    s = Streams(seed=10)
    s.set_face(1)
    for deg in (-45.0, 0.0, 45.0, 135.0, 180.0):
        s.move_to(deg, rate_dps=60.0)
        s.hold(26.0)
    s.move_to(225.0, rate_dps=60.0)
    s.hold(50.0)
    logic = RunLogic(SETTINGS, plan)
    records = closed(feed(logic, s.events()))
    assert [r.accepted for r in records] == [True] * 7
    assert records[6].t_start >= records[5].t_end
    assert [round(math.degrees(r.phi)) for r in records[5:]] == [225, 225]
    assert logic.progress.done_count(1) == 7
    assert logic.status().next_angle_deg == pytest.approx(180.0)


def test_reset_forgets_dwells_and_progress():
    s = full_small_run(seed=11)
    logic = RunLogic(SETTINGS, SMALL_PLAN)
    feed(logic, s.events())
    assert logic.progress.complete
    logic.reset()
    assert logic.accepted == [] and not logic.progress.complete


def test_a_later_repeat_of_the_same_angle_waits_for_the_table_to_move_first():
    plan = Plan.build('time_symmetric', step_deg=45.0, half_range_deg=45.0)
    s = Streams(seed=12)
    s.set_face(1)
    s.move_to(-45.0)          # first position; -45 comes again only at the end of the face
    s.hold(50.0)
    logic = RunLogic(SETTINGS, plan)
    records = closed(feed(logic, s.events()))
    assert [r.accepted for r in records] == [True]
    assert logic.state() == 'waiting_for_move'
    assert logic.status().next_angle_deg == pytest.approx(0.0)


def offset_dwell(seed: int, offset: float):
    """Return the one-dwell record of a run whose dwell mean is off by ``offset`` (m/s^2)."""
    base = Streams().y_of
    s2 = one_dwell_run(seed=seed, truth_y=lambda phi: base(phi) + offset)
    return closed(feed(RunLogic(SETTINGS, SMALL_PLAN), s2.events()))[0], base


def test_a_flicker_floor_is_invisible_to_the_window_scatter_of_one_dwell():
    # Each seed's dwell mean is off by a draw of a floor B = 0.5 ug (B^2 = 2.4e-11 (m/s^2)^2,
    # the white variance of the mean is about 1e-11): the dwell covariance, from the scatter
    # within the dwell, does not see it (method.noise estimates B from the whole run).
    b = 0.5e-6 * 9.80665
    rng = np.random.default_rng(7)
    chi2_white, chi2_with_floor, white = [], [], []
    for seed in range(40):
        offset = rng.normal(0.0, b, 3)
        rec, truth = offset_dwell(seed, offset)
        err = rec.y - truth(math.radians(45.0))
        chi2_white.append(float(err @ np.linalg.solve(rec.cov, err)))
        chi2_with_floor.append(float(err @ np.linalg.solve(rec.cov + b ** 2 * np.eye(3), err)))
        white.append(np.diag(rec.cov).mean())
    assert 2.0 < np.mean(chi2_with_floor) < 4.2
    assert np.mean(chi2_white) > 6.0
    assert np.mean(white) < 0.6 * b ** 2


def gap_run(gap_s: float):
    """Return the one-dwell run with the table readings of ``gap_s`` s mid-dwell removed."""
    s = one_dwell_run(seed=2)
    still_from = next(t for t, phi, vel in s.angle
                      if abs(phi - math.radians(45)) < 5 * ARCSEC and abs(vel) < 10 * ARCSEC)
    lo = still_from + 12 * NS
    s.angle = [a for a in s.angle if not lo < a[0] < lo + round(gap_s * NS)]
    return closed(feed(RunLogic(SETTINGS, SMALL_PLAN), s.events()))


def test_table_readings_may_pause_for_the_part_of_the_dwell_the_windows_may_miss():
    # SETTINGS: max_angle_gap_s 1 s, but (1 - min_coverage 0.9) * dwell_s 20 s = 2 s is longer
    accepted = gap_run(1.7)
    assert len(accepted) == 1 and accepted[0].accepted, accepted[0].reason
    rejected = gap_run(2.5)
    assert len(rejected) == 1 and not rejected[0].accepted
    assert re.fullmatch(r'table readings missing for 2\.[56]00 s > 2 s \(the longer of '
                        r'max_angle_gap_s 1 and \(1 - min_coverage\) \* dwell_s\)',
                        rejected[0].reason), rejected[0].reason


def accel_gap_run(gap_s: float):
    """Return the one-dwell run with the accelerometer windows of ``gap_s`` s mid-dwell removed."""
    s = one_dwell_run(seed=2)
    still_from = next(t for t, phi, vel in s.angle
                      if abs(phi - math.radians(45)) < 5 * ARCSEC and abs(vel) < 10 * ARCSEC)
    lo = still_from + 12 * NS
    s.accel = [a for a in s.accel if not lo < a[0] <= lo + round(gap_s * NS)]
    return closed(feed(RunLogic(SETTINGS, SMALL_PLAN), s.events()))


def test_a_gap_in_the_windows_is_not_coverage_the_window_after_it_covers_its_own_length():
    # SETTINGS: dwell_s 20 s, min_coverage 0.9, windows of 0.5 s
    accepted = accel_gap_run(1.5)
    assert len(accepted) == 1 and accepted[0].accepted, accepted[0].reason
    assert accepted[0].n_windows == 36  # 39 in 20 s, 3 lost
    # the window after an 8 s gap spans 8.5 s from its predecessor but covers 0.5 s: 23 windows
    rejected = accel_gap_run(8.0)
    assert len(rejected) == 1 and not rejected[0].accepted
    assert rejected[0].reason == ('accelerometer windows cover 57.5% of the dwell < min_coverage '
                                  '90%'), rejected[0].reason


# --- a table read by the operator (second_reading_tolerance_arcsec > 0) ---------------------

READ = RunSettings(**{**SETTINGS.__dict__, 'second_reading_tolerance_arcsec': 2.0})


def typed(s: Streams, readings: list[tuple[float, float]]) -> list[tuple]:
    """Return the events of ``s`` with its angles as the display driver publishes them.

    ``readings`` are (time [s], reading [deg]) typed by the operator; each poll of ``s`` carries
    the newest one, with velocity 0 at the first poll after it was typed and NaN on repeats.
    """
    polls = []
    pending = sorted(readings)
    last = None
    for stamp, _, _ in s.angle:
        fresh = False
        while pending and pending[0][0] * NS <= stamp:
            last, fresh = math.radians(pending.pop(0)[1]), True
        if last is not None:
            polls.append(('angle', stamp, last, 0.0 if fresh else math.nan))
    others = [('accel', *e) for e in s.accel] + [('face', *e) for e in s.face]
    return sorted(polls + others, key=lambda e: (e[1], e[0]))


def read_run(second_deg: float, third: tuple[float, float] | None = None):
    """Face 1 at -45°, the first position: set and read at 6 s, averaged to 31 s, read at 34 s.

    The display showed 0° before the block was mounted (face 1 at 0.5 s).
    """
    s = Streams(seed=31)
    s.hold(0.5)
    s.set_face(1)
    s.move_to(-45.0)
    s.hold(70.0)
    readings = [(0.1, 0.0), (6.0, -45.0 + 0.4 / 3600), (34.0, second_deg)]
    return s, typed(s, readings + ([third] if third else []))


def test_a_read_table_holds_the_dwell_until_the_second_reading_and_averages_both():
    s, events = read_run(-45.0 + 1.2 / 3600)
    logic = RunLogic(READ, SMALL_PLAN)
    before = [e for e in events if e[1] < 33 * NS]
    assert closed(feed(logic, before, flush=False)) == []
    assert logic.state() == 'waiting_for_reading'
    records = closed(feed(logic, events[len(before):], flush=False))
    assert [r.accepted for r in records] == [True], records[0].reason
    rec = records[0]
    assert math.degrees(rec.phi) * 3600 == pytest.approx(-45 * 3600 + 0.8, abs=1e-6)
    assert rec.n_angles == 2
    assert math.degrees(rec.phi_std) * 3600 == pytest.approx(0.8 / 2 ** 0.5, abs=1e-6)
    assert rec.t_end <= 6.2 + 25.0 + 1e-9
    assert logic.state() == 'waiting_for_move'


def test_a_second_reading_beyond_the_tolerance_rejects_the_dwell_and_repeats_the_position():
    s, events = read_run(-45.0 + 10.4 / 3600, third=(64.0, -45.0 + 10.0 / 3600))
    logic = RunLogic(READ, SMALL_PLAN)
    records = closed(feed(logic, events, flush=False))
    assert [r.accepted for r in records] == [False, True]
    assert re.fullmatch(r'second reading -44\.997111 deg differs by \+10\.0 arcsec from the first '
                        r'> second_reading_tolerance_arcsec 2', records[0].reason)
    assert logic.counters['dwells rejected on the second reading'] == 1
    # the repeat starts at the second reading and settles first: 34 s + 5 s
    assert records[1].t_start >= 39.0 and records[1].accepted
    assert math.degrees(records[1].phi) * 3600 == pytest.approx(-45 * 3600 + 10.2, abs=1e-6)
    assert logic.progress.done_count(1) == 1


def test_repeats_of_the_last_reading_never_start_a_dwell():
    s, events = read_run(-45.0)
    held = [e for e in events if not (e[0] == 'angle' and e[1] > 5 * NS)]
    held += [('angle', e[1], math.radians(0.0), math.nan) for e in events
             if e[0] == 'angle' and e[1] > 5 * NS]
    logic = RunLogic(READ, SMALL_PLAN)
    feed(logic, sorted(held, key=lambda e: (e[1], e[0])), flush=False)
    assert logic.records == [] and logic.state() == 'moving'


def test_a_read_dwell_without_its_second_reading_is_cut_off_by_the_end_of_the_data():
    s, events = read_run(-45.0)
    logic = RunLogic(READ, SMALL_PLAN)
    assert closed(feed(logic, [e for e in events if e[1] < 33 * NS])) == []
    assert logic.counters['dwells cut off by the end of the data'] == 1


def test_a_negative_second_reading_tolerance_is_refused_by_name():
    with pytest.raises(RunSettingsError, match=r'second_reading_tolerance_arcsec must be a finite '
                                               r'number >= 0, got -1'):
        RunSettings(second_reading_tolerance_arcsec=-1.0)
