"""Plottable monitoring: progress, dwell statistics, interim estimates and their series."""

import math
from pathlib import Path
import sys

import numpy as np
import pytest

from bacal_core.method.solver import EstimationError, MIN_DISTINCT_ANGLES
from bacal_core.run import monitoring
from bacal_core.run.config import StandConfig
from bacal_core.run.logic import RunLogic
from bacal_core.run.records import DwellRecord
from bacal_core.run.session import calibrate_run
from bacal_core.run.status import RunStatus

sys.path.insert(0, str(Path(__file__).resolve().parent))
from run_streams import feed, synthetic_run  # noqa: E402, I100

STAND = {'delta_arcsec': 25.0, 'g_local_mps2': 9.8192, 'level_arcsec': [0.0, 0.0],
         'settle_s': 1.0, 'dwell_s': 4.0, 'min_windows': 4, 'min_coverage': 0.75,
         'plan_step_deg': 45.0, 'max_angle_gap_s': 1.0, 'reorder_horizon_s': 0.5}


@pytest.fixture(scope='module')
def run() -> tuple[StandConfig, list[DwellRecord]]:
    config = StandConfig.from_values(STAND)
    logic = RunLogic(config.run_settings(), config.plan())
    feed(logic, synthetic_run().events())
    return config, list(logic.records)


def status(**changes) -> RunStatus:
    values: dict = {'state': 'settling', 'face': 2, 'face_request': 2, 'done': {1: 6, 2: 1},
                    'total': {1: 6, 2: 6}, 'dwell_countdown_s': 12.5, 'eta_s': 300.0,
                    'accepted': 7, 'rejected': 1, 'estimates': 0}
    values.update(changes)
    return RunStatus(**values)


def test_progress_names_every_count_and_the_countdown_of_its_phase():
    p = monitoring.progress(status(), 5).as_dict()
    assert list(p) == list(monitoring.PROGRESS_NAMES)
    assert (p['positions_done'], p['positions_total'], p['face2_done']) == (7.0, 12.0, 1.0)
    assert p['settling_left_s'] == 12.5 and math.isnan(p['averaging_left_s'])
    averaging = monitoring.progress(status(state='averaging'), 5).as_dict()
    assert averaging['averaging_left_s'] == 12.5 and math.isnan(averaging['settling_left_s'])
    waiting = monitoring.progress(status(state='waiting_for_data', dwell_countdown_s=None,
                                         eta_s=None, estimates=None), 5)
    assert math.isnan(waiting.as_dict()['eta_s']) and waiting.sigmas == ()


def test_a_dwell_gives_its_mean_and_the_sigma_of_that_mean(run):
    _, records = run
    first = records[0]
    s = monitoring.dwell_stats(first, 'block_7')
    assert s is not None and s.names == ('x', 'y', 'z') and s.frame_id == 'block_7'
    np.testing.assert_array_equal(s.values, first.y)
    np.testing.assert_array_equal(s.sigmas, np.sqrt(np.diag(first.cov)))
    assert s.stamp_ns == round(first.t_end * 1e9)
    rejected = DwellRecord(**{**first.__dict__, 'accepted': False, 'y': None, 'cov': None})
    assert monitoring.dwell_stats(rejected, 'block_7') is None


def test_interim_estimates_start_when_the_solver_accepts_the_dwells(run):
    config, records = run
    accepted = [r for r in records if r.accepted]
    face1 = sum(1 for r in accepted if r.face == 1)
    assert MIN_DISTINCT_ANGLES == 5
    for k in range(1, len(accepted) - face1 + 1):
        selected = accepted[:face1 + k]
        due = monitoring.interim_due(selected)
        assert due == (k >= MIN_DISTINCT_ANGLES), k
        if due:
            result = monitoring.interim_estimate(config, selected)
            assert len(result.run.dwells) == face1 + k
        else:
            with pytest.raises(EstimationError, match='too few distinct table angles on face 2'):
                monitoring.interim_estimate(config, selected)
    # a dwell repeated at the same angle is no new position
    again = DwellRecord(**{**accepted[face1].__dict__, 'index': 99})
    assert not monitoring.interim_due(accepted[:face1 + 4] + [again])


def test_an_interim_estimate_leaves_the_final_one_unchanged(run):
    config, records = run
    accepted = [r for r in records if r.accepted]
    before = calibrate_run(config, records, accepted, {'source': 'live'}).text
    interim = monitoring.interim_estimate(config, accepted[:-1])
    final = monitoring.interim_estimate(config, accepted)
    assert calibrate_run(config, records, accepted, {'source': 'live'}).text == before
    assert not np.array_equal(interim.value, final.value)
    again = calibrate_run(config, records, accepted, {'source': 'live'}).result
    np.testing.assert_array_equal(final.value, again.value)
    np.testing.assert_array_equal(final.sigma, again.sigma)


def test_the_series_of_an_estimate(run):
    config, records = run
    accepted = [r for r in records if r.accepted]
    result = monitoring.interim_estimate(config, accepted)
    series = monitoring.estimate_series(result, final=True, compute_s=0.25, stamp_ns=7,
                                        frame_id='block_7')
    assert list(series) == ['fit', 'parameters', 'residuals_x', 'residuals_y', 'residuals_z']
    fit = series['fit'].as_dict()
    assert list(fit) == list(monitoring.FIT_NAMES)
    assert fit['chi2'] == result.diagnostics.chi2 and fit['dof'] == result.diagnostics.dof
    assert (fit['dwells'], fit['dwells_face1'], fit['dwells_face2']) == (12.0, 6.0, 6.0)
    assert fit['final'] == 1.0 and fit['compute_s'] == 0.25
    assert fit['chi2_limit_99'] > fit['dof']
    params = series['parameters']
    assert params.names == tuple(result.names) and params.names[:3] == ('b_x', 'b_y', 'b_z')
    np.testing.assert_array_equal(params.values, result.value)
    np.testing.assert_array_equal(params.sigmas, result.sigma)
    z = series['residuals_z']
    assert len(z.names) == 12 and z.names[0] == 'face1 -45.000deg'
    assert z.names[-1] == 'face2 +225.000deg'
    np.testing.assert_array_equal(z.values, result.diagnostics.residuals_ug[:, 2])
    np.testing.assert_allclose(np.divide(z.values, z.sigmas),
                               result.diagnostics.normalized[:, 2], rtol=1e-12)
    assert all(s.stamp_ns == 7 for s in series.values())
    assert {s.frame_id for k, s in series.items() if k.startswith('residuals')} == {'block_7'}


def test_a_series_refuses_values_that_do_not_match_its_names():
    with pytest.raises(ValueError, match='2 values for 1 names'):
        monitoring.Series(('a',), (1.0, 2.0))
    with pytest.raises(ValueError, match='1 sigmas for 2 names'):
        monitoring.Series(('a', 'b'), (1.0, 2.0), (0.1,))
