"""Tests of the acceptance diagnostics of docs/method.md §4.8 on seeded synthetic runs."""

import dataclasses
import math

import numpy as np
import pytest

from bacal_core.method.diagnostics import (bias_jump_test, CONTROL_ANGLES_DEG, control_test,
                                           DiagnosticsError, evaluate)
from bacal_core.method.solver import estimate, EstimatorOptions
from bacal_core.model import predict
from bacal_core.run.dwell import Dwell, RunData
from bacal_core.run.plan import Plan
from bacal_core.uncertainty.covariance import NoiseModel
from bacal_core.units import ARCSEC, G0, UG
from bacal_core.validation.montecarlo import draw_truth, MonteCarloSetup, synthesize_run

PLAN = Plan.build('thesis')


def make(seed, setup=MonteCarloSetup(), jump=(0.0, 0.0, 0.0), edit=None):
    rng = np.random.default_rng(seed)
    truth = draw_truth(rng, setup)
    run = synthesize_run(truth, PLAN, rng, setup, bias_jump_ug=jump)
    if edit is not None:
        run = RunData([edit(d) for d in run.dwells], run.stand, run.metadata)
    est = estimate(run, setup.options())
    return truth, run, est


@pytest.fixture(scope='module')
def clean():
    truth, run, est = make(11)
    return truth, run, est, evaluate(run, est)


def test_clean_run_passes_every_test(clean):
    _, run, est, d = clean
    assert d.dof == 84 - 24
    assert d.chi2 == pytest.approx(est.chi2)
    assert 0.005 < d.p_value < 0.995 and d.chi2_ok
    assert set(d.redundant_pairs) == {'m_z', 'k_z', 'b_z', 'k_xz', 'k_yz', 'b_x_plus_gc_chi'}
    assert all(p.ok for p in d.redundant_pairs.values())
    assert not any(j['flagged'] for j in d.bias_jump.values())
    assert len(d.harmonics) == 2 * 3 * 2
    assert d.control is not None and d.control.passed
    assert d.control.source == 'calibration dwells (in-sample)'
    for face in (1, 2):
        assert np.all((d.residual_rms_ug(face) > 0.4) & (d.residual_rms_ug(face) < 1.6))


def test_residuals_are_those_of_the_estimate(clean):
    _, run, est, d = clean
    np.testing.assert_array_equal(d.residuals_ug, est.residuals_ug)
    R = np.linalg.inv(est.noise_weights)
    np.testing.assert_allclose(d.normalized * np.sqrt(np.einsum('kii->ki', R)), d.residuals_ug)


def test_bias_jump_sigmas_are_method_3_1():
    setup = MonteCarloSetup(noise=NoiseModel(sigma_ug=1.0), sigma_phi_arcsec=0.0)  # σ_a = 1 μg
    _, run, est = make(2, setup)
    jumps = bias_jump_test(run, est)
    assert jumps['x']['sigma_ug'] == pytest.approx(0.60, abs=0.01)
    assert jumps['z']['sigma_ug'] == pytest.approx(0.38, abs=0.01)


def test_bias_jump_is_flagged():
    _, run, est = make(4, jump=(6.0, 0.0, -4.0))
    d = evaluate(run, est)
    assert d.bias_jump['x']['flagged'] and d.bias_jump['z']['flagged']
    assert d.bias_jump['x']['value_ug'] == pytest.approx(6.0, abs=3.5 * d.bias_jump['x']
                                                         ['sigma_ug'])
    assert d.bias_jump['z']['value_ug'] == pytest.approx(-4.0, abs=3.5 * d.bias_jump['z']
                                                         ['sigma_ug'])
    assert not d.redundant_pairs['b_z'].ok and not d.redundant_pairs['b_x_plus_gc_chi'].ok


def test_scale_factor_change_between_faces_breaks_the_m_z_pair():
    def bump(d):
        if d.face != 2:
            return d
        return dataclasses.replace(d, y=d.y * np.array([1.0, 1.0, 1.0 + 10e-6]))
    _, run, est = make(5, edit=bump)
    pair = evaluate(run, est).redundant_pairs['m_z']
    assert not pair.ok
    assert pair.difference == pytest.approx(10.0, abs=3.5 * pair.sigma)


def test_third_harmonic_is_found():
    # On ±45° arcs sin 3φ is close to the model's sin φ: its 1σ is ≈ 1 μg at σ_a = 1 μg.
    def add3(d):
        return dataclasses.replace(d, y=d.y + np.array([0.0, 0.0, 8.0]) * UG * G0
                                   * math.sin(3 * d.phi))
    _, run, est = make(6, edit=add3)
    h = {(x.face, x.channel, x.order): x for x in evaluate(run, est).harmonics}
    for face in (1, 2):
        z3 = h[(face, 'z', 3)]
        assert z3.significant
        assert z3.sin_ug == pytest.approx(8.0, abs=3.5 * z3.amplitude_ug / math.sqrt(
            z3.statistic))
        assert not h[(face, 'x', 4)].significant
        assert not h[(face, 'y', 3)].significant


def control_dwells(truth, rng, offset_ug=(0.0, 0.0, 0.0)):
    dwells = []
    sigma = UG * G0
    for face in (1, 2):
        for a in CONTROL_ANGLES_DEG:
            phi = math.radians(a)
            y = predict(np.array([phi + 0.2 * ARCSEC * rng.standard_normal()]), face,
                        truth.params, truth.stand)[0] * G0
            y = y + np.asarray(offset_ug) * sigma + sigma * rng.standard_normal(3)
            dwells.append(Dwell(face, phi, y, np.eye(3) * sigma ** 2, 0.0, 200.0))
    return dwells


def test_control_test_passes_and_fails(clean):
    truth, run, est, _ = clean
    rng = np.random.default_rng(8)
    good = control_test(control_dwells(truth, rng), est, run.stand)
    assert good.passed
    assert good.limit_ug == pytest.approx(4.848 * run.stand.g_ratio, rel=1e-3)
    assert good.residuals_ug.shape == (28, 3)
    bad = control_test(control_dwells(truth, rng, offset_ug=(8.0, 0.0, 0.0)), est, run.stand)
    assert not bad.passed
    assert bad.max_abs_ug[0] > bad.limit_ug


def test_control_test_needs_dwells(clean):
    _, run, est, _ = clean
    with pytest.raises(DiagnosticsError, match='control test: no dwells given'):
        control_test([], est, run.stand)


def test_fixed_chi_reports_the_estimated_jumps():
    rng = np.random.default_rng(9)
    truth = draw_truth(rng)
    told = dataclasses.replace(truth.told, chi_known=truth.params.chi)
    truth = dataclasses.replace(truth, told=told)
    run = synthesize_run(truth, PLAN, rng, bias_jump_ug=(0.0, 7.0, 0.0))
    est = estimate(run, EstimatorOptions(chi_mode='fixed'))
    d = evaluate(run, est)
    assert d.bias_jump['x']['source'] == 'estimated jump2_b_x'
    assert 'b_z' not in d.redundant_pairs
    assert any('bias jumps are estimated' in n for n in d.notes)


def test_fixed_chi_does_not_flag_the_estimated_jumps():
    rng = np.random.default_rng(4)
    truth = draw_truth(rng)
    truth = dataclasses.replace(truth, told=dataclasses.replace(truth.told,
                                                                chi_known=truth.params.chi))
    run = synthesize_run(truth, PLAN, rng, bias_jump_ug=(6.0, 0.0, -4.0))
    est = estimate(run, EstimatorOptions(chi_mode='fixed'))
    d = evaluate(run, est)
    # with χ fixed the jumps are parameters (a power-cycled block): estimated, not failures
    for ch, true in (('x', 6.0), ('z', -4.0)):
        assert abs(d.bias_jump[ch]['z']) > 3.0
        assert d.bias_jump[ch]['value_ug'] == pytest.approx(true, abs=4 * d.bias_jump[ch][
            'sigma_ug'])
        assert not d.bias_jump[ch]['flagged']


def test_rejects_an_estimate_of_another_run(clean):
    _, run, est, _ = clean
    short = RunData(run.dwells[:-1], run.stand)
    with pytest.raises(DiagnosticsError, match=r'shape \(28, 3\), the run has 27 dwells'):
        evaluate(short, est)
