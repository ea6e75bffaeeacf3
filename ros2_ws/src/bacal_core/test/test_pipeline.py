"""Tests of the calibration facade: estimate + consider covariance + diagnostics + file."""

import dataclasses

import numpy as np
import pytest

from bacal_core.files.calfile import read_calibration
from bacal_core.method.solver import EstimatorOptions
from bacal_core.model import block_output
from bacal_core.parameters import PARAMETER_NAMES, REQUIREMENTS
from bacal_core.pipeline import calibrate, CalibrationError
from bacal_core.report import content
from bacal_core.run.plan import Plan
from bacal_core.uncertainty.covariance import NoiseModel, Priors
from bacal_core.uncertainty.design import predict_plan_accuracy, Timing
from bacal_core.uncertainty.envelope import cap_directions
from bacal_core.units import G0
from bacal_core.validation.montecarlo import (draw_truth, estimation_error, MonteCarloSetup,
                                              synthesize_run)

#: The thesis design of docs/method.md §6.4: σ_a = 1 μg per averaged output.
SETUP = MonteCarloSetup(noise=NoiseModel(sigma_ug=1.0))


@pytest.fixture(scope='module')
def case():
    rng = np.random.default_rng(21)
    truth = draw_truth(rng, SETUP)
    run = synthesize_run(truth, Plan.build('thesis'), rng, SETUP)
    result = calibrate(run, EstimatorOptions(), Priors(), {'run_id': 'seed-21'}, lm_check=True)
    return truth, run, result


def test_estimate_is_within_its_total_sigma(case):
    truth, _, result = case
    err = estimation_error(result.estimate, truth)
    sigma = result.sigma[:24]
    assert np.all(np.abs(err) < 4.0 * sigma), dict(zip(PARAMETER_NAMES, err / sigma))


def test_total_covariance_adds_the_consider_terms(case):
    _, _, result = case
    assert np.all(result.sigma >= result.sigma_noise - 1e-12)
    i = result.names.index('e_x')
    assert result.sigma[i] > 2.0 * result.sigma_noise[i]    # λ-limited (docs/method.md §5.4)
    np.testing.assert_allclose(result.noise_covariance, result.estimate.covariance,
                               rtol=1e-6, atol=1e-9)


def test_accuracy_at_the_thesis_design(case):
    _, _, result = case
    # docs/method.md §6.4 at the nominal block; at this raw block observed 1.846, 2.054, 0.678
    assert result.envelope[10.0].worst_ug == pytest.approx(1.85, abs=0.02)
    assert result.envelope[45.0].worst_ug == pytest.approx(2.05, abs=0.02)
    assert result.envelope_noise[10.0].worst_ug == pytest.approx(0.68, abs=0.02)
    assert set(result.requirements) == set(REQUIREMENTS)
    assert all(r['passed'] for r in result.requirements.values())
    assert result.envelope_passed == {10.0: True, 45.0: True}


def test_verdict_is_written_into_the_file(case):
    _, _, result = case
    verdict = result.verdict
    assert verdict.passed and verdict.failed == []
    assert {'b_x σ', '±10° cap', 'χ²', 'convergence', 'm_z', 'jump_b_x'} <= set(verdict.checks)
    accuracy = read_calibration(result.to_yaml()).sections['accuracy']
    assert accuracy['passed'] is True and accuracy['failed'] == []
    assert accuracy['checks'] == verdict.checks


def test_verdict_fails_on_any_check(case):
    _, _, result = case
    d = result.diagnostics
    pair = next(iter(d.redundant_pairs.values()))
    bad = dataclasses.replace(d, redundant_pairs={
        **d.redundant_pairs, pair.name: dataclasses.replace(pair, difference=10 * pair.sigma)})
    verdict = dataclasses.replace(result, diagnostics=bad).verdict
    assert not verdict.passed and verdict.failed == [pair.name]
    stuck = dataclasses.replace(result.estimate, converged=False)
    assert dataclasses.replace(result, estimate=stuck).verdict.failed == ['convergence']


def test_verdict_names_the_reasons_and_the_file_carries_them(case):
    _, _, result = case
    assert result.verdict.status == 'accepted' and result.verdict.reasons == []
    assert read_calibration(result.to_yaml()).accepted
    assert 'plan complete' not in result.verdict.checks       # no plan given to calibrate
    short = dataclasses.replace(result, plan_missing=['face 2 at 45°', 'face 2 at 225°'])
    assert short.verdict.failed == ['plan complete']
    assert short.verdict.reasons == ['plan complete: no accepted dwell at face 2 at 45°, face 2 '
                                     'at 225°']
    cal = read_calibration(short.to_yaml())
    assert cal.status == 'not_accepted' and cal.reasons == short.verdict.reasons
    mirror = result.estimate.value.copy()
    mirror[result.names.index('m_x')] = -2e6
    wrong = dataclasses.replace(result, estimate=dataclasses.replace(result.estimate,
                                                                     value=mirror))
    assert wrong.verdict.failed == ['physically plausible']
    assert wrong.verdict.reasons == ['physically plausible: m_x = -2000000 ppm: gain 1 + m ≤ 0, '
                                     'the mirror solution']


def test_a_bias_jump_tells_the_operator_to_re_estimate_with_chi_fixed(case):
    _, _, result = case
    d = result.diagnostics
    jumped = dataclasses.replace(d, bias_jump={**d.bias_jump, 'x': {
        **d.bias_jump['x'], 'value_ug': 6.0, 'z': 6.0 / d.bias_jump['x']['sigma_ug'],
        'flagged': True}})
    verdict = dataclasses.replace(result, diagnostics=jumped).verdict
    assert verdict.failed == ['jump_b_x']
    assert 'the bias changed between the faces' in verdict.reasons[0]
    assert verdict.reasons[0].endswith('./bacal replay RECORDING --chi fixed --chi-arcsec X')


def test_two_step_equals_lm(case):
    _, _, result = case
    assert result.lm_difference_over_sigma < 1e-8  # observed 2.0e-9 (docs/method.md §4.7)


def test_file_round_trip(case):
    _, _, result = case
    cal = read_calibration(result.to_yaml())
    assert cal.names == result.names
    np.testing.assert_array_equal([cal.values[n] for n in result.names], result.value)
    np.testing.assert_array_equal([cal.sigmas[n] for n in result.names], result.sigma)
    np.testing.assert_array_equal(cal.C_stand_block, result.C_stand_block)
    cov = cal.sections['covariance']
    assert cov['order'] == result.names
    np.testing.assert_array_equal(cov['total'], result.total_covariance)
    assert cal.sections['provenance']['run_id'] == 'seed-21'
    assert len(cal.sections['residuals']) == len(result.run.dwells)
    assert cal.sections['diagnostics']['dof'] == 60


def test_report_reads_everything_it_needs_from_the_file(case):
    _, _, result = case
    data = content.from_calibration(read_calibration(result.to_yaml()))
    assert data.missing == []
    assert sorted(data.envelope) == [10, 45]
    assert len(data.iterations) == len(result.estimate.iterations)


def test_compensated_force_error_is_within_the_predicted_envelope(case):
    truth, _, result = case
    comp = read_calibration(result.to_yaml()).compensator()
    up, _ = cap_directions(10.0)
    f = up * truth.stand.g_ratio
    y = block_output(f @ truth.params.C_stand_block, truth.params) * G0
    err_ug = (comp.stand_frame(y) / G0 - f) / 1e-6
    # λ₁ makes the estimated stand frame differ from the truth's about the table axis; the
    # envelope's total covariance carries that, so the error stays within a few σ of it.
    assert np.all(np.max(np.abs(err_ug), axis=0) < 4.0 * result.envelope[10.0].max_ug)


def test_fixed_chi_needs_a_prior(case):
    truth, run, _ = case
    stand = dataclasses.replace(run.stand, chi_known=truth.params.chi)
    with pytest.raises(CalibrationError, match='needs priors.chi_sigma_arcsec'):
        calibrate(dataclasses.replace(run, stand=stand), EstimatorOptions(chi_mode='fixed'))


def test_fixed_chi_reports_the_attested_value(case):
    truth, run, _ = case
    stand = dataclasses.replace(run.stand, chi_known=truth.params.chi)
    result = calibrate(dataclasses.replace(run, stand=stand), EstimatorOptions(chi_mode='fixed'),
                       Priors(chi_sigma_arcsec=1.0))
    i = result.names.index('chi')
    assert result.value[i] == pytest.approx(truth.params.report()['chi'])
    assert result.sigma[i] == 1.0
    assert 'jump2_b_y' in result.names
    assert read_calibration(result.to_yaml()).units['jump2_b_y'] == 'ug'


def test_drift_extension_is_carried_through():
    rng = np.random.default_rng(22)
    truth = draw_truth(rng, SETUP)
    run = synthesize_run(truth, Plan.build('time_symmetric'), rng, SETUP)
    result = calibrate(run, EstimatorOptions(drift=True))
    assert result.names[24:] == ['d_x', 'd_y', 'd_z']
    # docs/method.md §3.2: σ(drift) ≈ 0.1-0.25 μg/h with the time-symmetric schedule
    # (σ_a = 1 μg); the file carries the design tool's value for this plan and timing.
    acc = predict_plan_accuracy(Plan.build('time_symmetric'), SETUP.averaging_s,
                                SETUP.noise, SETUP.sigma_phi_arcsec, drift=True,
                                timing=Timing(SETUP.settle_s, 0.0))
    cov = acc.covariance
    predicted = [cov.sigma_noise[cov.names.index(n)] for n in ('d_x', 'd_y', 'd_z')]
    np.testing.assert_allclose(result.sigma[24:], predicted, rtol=1e-2)
    assert any('drift is estimated' in n for n in result.diagnostics.notes)
    cal = read_calibration(result.to_yaml())
    assert cal.units['d_z'] == 'ug/h'


#: Face-2 bias change x, y, z of a power-cycled block, μg.
JUMP_UG = (6.0, 5.0, -4.0)


def jump_run(seed: int = 21, attested: bool = True):
    rng = np.random.default_rng(seed)
    truth = draw_truth(rng, SETUP)
    if attested:
        truth = dataclasses.replace(truth, told=dataclasses.replace(
            truth.told, chi_known=truth.params.chi))
    return truth, synthesize_run(truth, Plan.build('thesis'), rng, SETUP, bias_jump_ug=JUMP_UG)


@pytest.fixture(scope='module')
def jumped():
    truth, run = jump_run()
    return truth, calibrate(run, EstimatorOptions(), Priors(chi_sigma_arcsec=0.5))


def test_a_bias_jump_brings_the_chi_fixed_estimate_beside_the_calibration(jumped):
    truth, result = jumped
    assert result.options.chi_mode == 'estimate' and 'jump2_b_x' not in result.names
    assert {'jump_b_x', 'jump_b_z'} <= set(result.verdict.failed)
    chi = truth.params.report()['chi']
    reason = next(r for r in result.verdict.reasons if r.startswith('jump_b_x'))
    assert "the χ-fixed estimate is in the file's alternative section" in reason
    assert reason.endswith(f'./bacal replay RECORDING --chi fixed --chi-arcsec {chi:g}')
    cal = read_calibration(result.to_yaml())
    # the calibration stays the χ-estimated one: nothing is silently replaced
    assert cal.status == 'not_accepted' and 'jump2_b_x' not in cal.values
    np.testing.assert_array_equal([cal.values[n] for n in result.names], result.value)
    alt = cal.sections['alternative']
    assert alt['options'] == {'chi_mode': 'fixed', 'chi_arcsec': pytest.approx(chi),
                              'chi_sigma_arcsec': 0.5}
    assert 'power cycle, shock' in alt['reason']
    assert alt['parameters']['chi'] == {'value': pytest.approx(chi), 'sigma': 0.5,
                                        'unit': 'arcsec'}
    assert alt['chi2'] == result.alternative.diagnostics.chi2
    assert alt['verdict']['status'] == result.alternative.verdict.status
    for ch, injected in zip('xyz', JUMP_UG):
        p = alt['parameters'][f'jump2_b_{ch}']
        assert abs(p['value'] - injected) < 4.0 * p['sigma'], (ch, p)


def test_no_alternative_without_a_jump(case):
    _, _, result = case
    assert result.alternative is None
    assert 'alternative' not in read_calibration(result.to_yaml()).sections


def test_a_jump_without_an_attested_chi_says_so():
    _, run = jump_run(attested=False)
    result = calibrate(run, EstimatorOptions(), Priors(chi_sigma_arcsec=0.5))
    assert result.alternative is None
    assert 'alternative' not in read_calibration(result.to_yaml()).sections
    reason = next(r for r in result.verdict.reasons if r.startswith('jump_b_x'))
    assert 'the stand attests no χ' in reason
    assert reason.endswith('--chi fixed --chi-arcsec X')
