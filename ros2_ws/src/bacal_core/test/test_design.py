"""Tests of the plan design tool and its figures (docs/method.md §5.4, §6.4).

Every figure §6.4 prints is compared with the code within its printed rounding (abs 0.005 for
two decimals, 0.05 for one); the bracketed figures of the source reconstruction are checked
under the assumptions §6.4 names for them.
"""

import math
import re

import numpy as np
import pytest

from bacal_core.model import Parameters, Stand
from bacal_core.parameters import PARAMETER_NAMES
from bacal_core.run.plan import Plan, PlanPosition
from bacal_core.tools import design as design_cli
from bacal_core.uncertainty.covariance import (information, invert_information, noise_covariances,
                                               NoiseModel, observation_jacobian,
                                               output_slope, Priors)
from bacal_core.uncertainty.design import predict_plan_accuracy, Systematics, Timing
from bacal_core.uncertainty.envelope import bias_envelope

#: G = g_loc / g0 of the method test vectors (docs/method.md Appendix A).
G_LOCAL = 9.8192 / 9.80665


def envelope_row(text: str, label: str) -> list[float]:
    line = next(ln for ln in text.splitlines() if ln.startswith(label))
    return [float(v) for v in re.findall(r'\d+\.\d+', line)]


def worst(acc, label='all'):
    row = acc.envelope[label] if label in acc.envelope else acc.systematic[label]
    return row[10.0].worst_ug, row[45.0].worst_ug


def test_thesis_design_at_one_microg_prints_method_6_4():
    text = design_cli.run(['--step-deg', '15', '--averaging-s', '200', '--sigma-a-ug', '1'])
    assert 'plan thesis: 28 positions (14 on face 1, 14 on face 2)' in text
    row = envelope_row(text, 'all')
    assert max(row[0:3]) == pytest.approx(1.84, abs=0.005)   # max over the ±10° cap
    assert max(row[6:9]) == pytest.approx(2.05, abs=0.005)   # max over the ±45° cap
    noise = envelope_row(text, 'noise only')
    assert max(noise[0:3]) == pytest.approx(0.68, abs=0.005)
    assert max(noise[6:9]) == pytest.approx(1.10, abs=0.005)
    assert re.search(r'^m_x\s+ppm\s+\S+\s+1\.6\d+\s+5\s+yes$', text, re.MULTILINE)


def test_longer_averaging_helps_little():
    short = envelope_row(design_cli.run(['--averaging-s', '50']), 'all')
    long = envelope_row(design_cli.run(['--averaging-s', '800']), 'all')
    assert max(short[0:3]) == pytest.approx(1.94, abs=0.005)
    assert max(long[0:3]) == pytest.approx(1.79, abs=0.005)


def test_time_symmetric_drift_row_on_the_command_line():
    text = design_cli.run(['--schedule', 'time_symmetric', '--drift', '--table-noise-arcsec', '0',
                           '--sigma-a-ug', '1'])
    noise = envelope_row(text, 'noise only')
    assert max(noise[0:3]) == pytest.approx(0.45, abs=0.005)
    assert max(noise[6:9]) == pytest.approx(0.76, abs=0.005)


def test_bad_step_is_one_line_and_status_1(capsys):
    assert design_cli.main(['--step-deg', '7']) == 1
    err = capsys.readouterr().err
    assert err.count('\n') == 1
    assert err.startswith('design: half_range_deg=45 is not a whole number of step_deg=7')


@pytest.fixture(scope='module')
def thesis():
    return predict_plan_accuracy(Plan.build('thesis'), systematics=Systematics(
        drift_ug_per_h=1.0, encoder_arcsec=(0.4, 0.4)))


# label -> (max ±10°, max ±45°) μg as §6.4 prints them (two decimals).
CONTRIBUTIONS_6_4 = {
    'noise only': (0.68, 1.10), '+ lambda': (1.84, 1.86), '+ Delta': (0.73, 1.53),
    '+ G': (1.07, 1.31), 'all': (1.84, 2.05),
    'enc 1phi 0.4"': (1.00, 1.61), 'enc 2phi 0.4"': (0.86, 1.51), 'drift 1/h': (1.01, 1.09),
}


@pytest.mark.parametrize('label', list(CONTRIBUTIONS_6_4))
def test_contribution_rows_are_method_6_4(thesis, label):
    assert worst(thesis, label) == pytest.approx(CONTRIBUTIONS_6_4[label], abs=0.005)


def test_g_at_10_ppm_row_is_method_6_4():
    acc = predict_plan_accuracy(Plan.build('thesis'), priors=Priors(g_sigma_ppm=10.0))
    assert worst(acc, '+ G') == pytest.approx((10.0, 10.0), abs=0.05)


@pytest.mark.parametrize('drift, expected', [(True, (0.45, 0.76)), (False, (0.37, 0.72))])
def test_time_symmetric_drift_row_is_method_6_4(drift, expected):
    acc = predict_plan_accuracy(Plan.build('time_symmetric'), sigma_phi_arcsec=0.0, drift=drift)
    assert worst(acc, 'noise only') == pytest.approx(expected, abs=0.005)
    if drift:
        assert np.all(acc.covariance.sigma_noise[24:] < 0.235)   # σ(drift) ≤ 0.23 μg/h


UPRIGHT_ONLY = Plan('upright only', tuple(PlanPosition(face, math.radians(a)) for face in (1, 2)
                                          for a in range(-45, 46, 15)))

# (plan, design kwargs, §6.4 (max ±10°, max ±45°), the source's ±10° figure).
SCANS = [
    (Plan.build('thesis', step_deg=5.0), {}, (1.76, 1.92), 1.77),
    (Plan.build('thesis', step_deg=45.0), {}, (2.06, 2.19), 2.06),
    (Plan.build('thesis'), {'averaging_s': 50.0, 'noise': NoiseModel()}, (1.94, 2.32), 1.94),
    (Plan.build('thesis'), {'averaging_s': 200.0, 'noise': NoiseModel()}, (1.82, 2.00), 1.83),
    (Plan.build('thesis'), {'averaging_s': 800.0, 'noise': NoiseModel()}, (1.79, 1.92), 1.80),
    (Plan.build('thesis', half_range_deg=30.0), {}, (1.89, 2.91), 1.89),
    (Plan.build('thesis', half_range_deg=60.0), {}, (1.82, 1.94), 1.82),
    (Plan.build('thesis'), {'sigma_phi_arcsec': 0.0}, (1.80, 2.00), 1.80),
    (Plan.build('thesis'), {'sigma_phi_arcsec': 0.4}, (1.96, 2.15), 1.97),
    (Plan.build('thesis'), {'sigma_phi_arcsec': 1.0}, (2.56, 2.56), 2.57),
    (Plan.build('thesis'), {'priors': Priors(0.25, 0.25)}, (1.09, 1.51), 1.09),
    (Plan.build('thesis'), {'priors': Priors(1.0, 1.0)}, (3.49, 3.58), 3.50),
    (Plan.build('thesis'), {'priors': Priors(2.0, 2.0)}, (6.89, 6.93), 6.90),
]
SCAN_IDS = ['step 5', 'step 45', '50 s', '200 s', '800 s', '±30', '±60', 'table 0', 'table 0.4',
            'table 1', 'priors 0.25', 'priors 1', 'priors 2']


@pytest.mark.parametrize('plan, kwargs, expected, source_10', SCANS, ids=SCAN_IDS)
def test_design_scans_are_method_6_4(plan, kwargs, expected, source_10):
    assert worst(predict_plan_accuracy(plan, **kwargs)) == pytest.approx(expected, abs=0.005)
    # §6.4 "Last digits": with the local G the source's ±10° figure is reproduced.
    local = predict_plan_accuracy(plan, stand=Stand(g_ratio=G_LOCAL), **kwargs)
    assert worst(local)[0] == pytest.approx(source_10, abs=0.005)


def test_upright_only_scan_is_method_6_4():
    assert worst(predict_plan_accuracy(UPRIGHT_ONLY)) == pytest.approx((61.6, 68.0), abs=0.05)
    # The one ±10° figure the local G does not bring to the source's 61.
    local = predict_plan_accuracy(UPRIGHT_ONLY, stand=Stand(g_ratio=G_LOCAL))
    assert worst(local)[0] == pytest.approx(61.6, abs=0.05)


@pytest.mark.parametrize('label, source_10', [('noise only', 0.68), ('+ lambda', 1.84),
                                              ('+ Delta', 0.73), ('+ G', 1.07), ('all', 1.85)])
def test_local_g_gives_the_source_contribution_column(label, source_10):
    local = predict_plan_accuracy(Plan.build('thesis'), stand=Stand(g_ratio=G_LOCAL))
    assert worst(local, label)[0] == pytest.approx(source_10, abs=0.005)


def encoder_spans(order: int, phase_step_deg: int, sigma_phi_arcsec: float) -> np.ndarray:
    """Return [[min, max] over the phases] of the worst-axis encoder error, per cap, μg."""
    plan, stand, params, names = Plan.build('thesis'), Stand(), Parameters.zeros(), \
        list(PARAMETER_NAMES)
    phi = np.array([p.phi for p in plan.positions])
    face = np.array([p.face for p in plan.positions])
    slope = output_slope(phi, face, params, stand)
    R = noise_covariances(np.broadcast_to(np.eye(3), (phi.size, 3, 3)), slope, sigma_phi_arcsec)
    info, HtW = information(observation_jacobian(phi, face, params, stand, names), R)
    P = invert_information(info, names)
    amps = (0.4, 0.0) if order == 1 else (0.0, 0.4)
    (errors,) = Systematics(encoder_arcsec=amps).output_errors(
        phi, Timing().mid_times(plan, 200.0), slope).values()   # phases 0°, 15°, ..., 345°
    per_phase = [bias_envelope(P @ HtW @ dy.ravel(), params, names, (10.0, 45.0), 1.0)
                 for dy in errors[::phase_step_deg // 15]]
    worst_axis = np.array([[b[cap].worst_ug for cap in (10.0, 45.0)] for b in per_phase])
    return np.stack([worst_axis.min(axis=0), worst_axis.max(axis=0)], axis=1)


def test_encoder_spans_of_the_source():
    # §6.4: no table noise in the weights and the phase in 45° steps give the source's spans.
    np.testing.assert_allclose(encoder_spans(1, 45, 0.0), [[0.33, 1.37], [0.97, 1.65]],
                               atol=0.005)
    np.testing.assert_allclose(encoder_spans(2, 45, 0.0), [[0.72, 0.89], [0.86, 1.67]],
                               atol=0.005)
    np.testing.assert_allclose(encoder_spans(1, 45, 0.0), [[0.3, 1.4], [1.0, 1.7]], atol=0.05)
    np.testing.assert_allclose(encoder_spans(2, 45, 0.0), [[0.7, 0.9], [0.9, 1.7]], atol=0.05)
    # The worst phase of the 15° grid with the table noise is the §6.4 row.
    assert encoder_spans(1, 15, 0.2)[:, 1] == pytest.approx([1.00, 1.61], abs=0.005)


def test_unmodelled_drift_of_the_source():
    # §6.4: no table noise and 30 min between the faces give the source's 1.0 / 1.3.
    acc = predict_plan_accuracy(Plan.build('thesis'), sigma_phi_arcsec=0.0,
                                timing=Timing(settle_s=60.0, remount_s=1800.0),
                                systematics=Systematics(drift_ug_per_h=1.0))
    assert worst(acc, 'drift 1/h') == pytest.approx((1.03, 1.29), abs=0.005)
    assert worst(acc, 'drift 1/h') == pytest.approx((1.0, 1.3), abs=0.05)


def test_modelled_drift_of_the_source():
    # §6.4: 7500 s between the faces give the source's 0.60 / 0.86, σ(drift) still ≤ 0.23.
    acc = predict_plan_accuracy(Plan.build('time_symmetric'), sigma_phi_arcsec=0.0, drift=True,
                                timing=Timing(settle_s=60.0, remount_s=7500.0))
    assert worst(acc, 'noise only') == pytest.approx((0.60, 0.86), abs=0.005)
    assert np.all(acc.covariance.sigma_noise[24:] < 0.235)


def test_method_5_4_cells_that_differ_from_the_source(thesis):
    s = dict(zip(thesis.covariance.names, thesis.covariance.sigma))
    # e_x, e_y: 0.365″ (printed 0.36″); k_xz ... k_zy: 0.805-0.809 (printed 0.81 μg/g²).
    assert (s['e_x'], s['e_y']) == pytest.approx((0.365, 0.365), abs=0.0005)
    cross = [s[n] for n in ('k_xz', 'k_yz', 'k_zx', 'k_zy')]
    assert min(cross) == pytest.approx(0.805, abs=0.0005)
    assert max(cross) == pytest.approx(0.809, abs=0.0005)
    assert cross == pytest.approx([0.81] * 4, abs=0.005)


def test_gamma_table_cells_that_differ_from_the_source():
    # docs/method.md §1.5 prints the source's σk_x = 4.2 at γ = 30° and max ±45° x = 2.3 at
    # γ = 35.26°; the code gives 4.255 and 2.377 (4.3 and 2.4 at the table's one decimal).
    acc = predict_plan_accuracy(Plan.build('thesis'), stand=Stand(gamma=math.radians(30.0)))
    assert dict(zip(acc.covariance.names, acc.covariance.sigma))['k_x'] == pytest.approx(
        4.255, abs=0.0005)
    acc = predict_plan_accuracy(Plan.build('thesis'), stand=Stand(gamma=math.radians(35.26)))
    assert acc.envelope['all'][45.0].max_ug[0] == pytest.approx(2.377, abs=0.0005)
