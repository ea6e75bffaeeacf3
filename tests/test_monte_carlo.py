"""Monte Carlo validation of the estimator and its error bars (docs/method.md §6.5).

Per run a truth is drawn (b ~ 1 mg, m ~ 1e-3, η ~ 300″, k ~ 30 μg/g², β, χ ~ 20″, Δ ~ 30″,
misalignment up to 5°), the estimator is told λ = 0 (true λ ~ 0.5″), Δ with a 0.5″ error and
G with a 1 ppm error; the table noise is 0.2″. The run is the production configuration: each
averaged output has the noise of the production dwell (N = 10 μg·√s over 200 s plus the floor
B = 0.5 μg the node adds: σ_a = 0.87 μg) and the estimator runs with `EstimatorOptions()`, the
options of the estimator node and replay (polar initializer, information-form step (a)). The
averaged dwells come straight from ``model.predict`` with seeded noise. The estimate must be
unbiased, its total (consider) covariance must describe the spread, and the two-step iteration
must equal the LM cross-check.
"""

import numpy as np
import pytest

from bacal_core.method.crosscheck import estimate_lm
from bacal_core.method.solver import estimate, EstimatorOptions
from bacal_core.parameters import INDEX, PARAMETER_NAMES
from bacal_core.run.plan import Plan
from bacal_core.uncertainty.covariance import NoiseModel, Priors
from bacal_core.units import ARCSEC
from bacal_core.validation.montecarlo import (draw_truth, estimation_error, MonteCarloSetup,
                                              run_trial, summarize, synthesize_run)

N_RUNS = 500
N_LM = 20

pytestmark = pytest.mark.slow


@pytest.fixture(scope='module')
def trials():
    return [run_trial(seed) for seed in range(N_RUNS)]


@pytest.fixture(scope='module')
def summary(trials):
    return summarize(trials)


def test_every_run_converges_within_five_iterations(summary):
    assert summary.converged.all()
    assert summary.iterations.max() <= 5


def test_estimates_are_unbiased(summary):
    # 3.5 standard errors of a mean of N_RUNS, in units of the predicted sigma.
    limit = 3.5 * summary.spread_ratio / np.sqrt(N_RUNS)
    bad = {n: round(float(m), 3) for n, m, lim in
           zip(PARAMETER_NAMES, summary.mean_over_sigma, limit) if abs(m) > lim}
    assert not bad, f'biased (mean / sigma):\n{summary.table()}'


def test_spread_matches_the_predicted_total_sigma(summary):
    # a standard deviation of N_RUNS draws has a standard error of 1 / sqrt(2 N_RUNS) = 0.032:
    # the band is 3.8 of them (observed 0.92-1.06 over the 24 parameters)
    ratio = summary.spread_ratio
    bad = {n: round(float(r), 3) for n, r in zip(PARAMETER_NAMES, ratio)
           if not 0.88 <= r <= 1.12}
    assert not bad, f'MC std / predicted sigma out of [0.88, 1.12]: {bad}\n{summary.table()}'


def test_nees_is_consistent_with_24(summary):
    # Mean of N_RUNS chi2(24) draws: 24 ± sqrt(48 / N_RUNS) = 24 ± 0.31; band: docs/method.md §6.5.
    assert 23.0 <= summary.nees.mean() <= 25.0


def test_noise_only_covariance_is_overconfident(summary):
    # docs/method.md §6.5: NEES ≈ 167 without the consider terms.
    assert summary.nees_noise_only.mean() > 100.0


def test_two_step_equals_lm(trials):
    worst = 0.0
    for trial in trials[:N_LM]:
        lm = estimate_lm(trial.run, EstimatorOptions())
        sigma = trial.estimate.sigma
        worst = max(worst, float(np.max(np.abs(lm.value - trial.estimate.value) / sigma)))
    assert worst < 1e-7  # observed 1.8e-8 (docs/method.md §4.7)


def told_error_shift(seed, **told):
    """Estimate a noise-free run twice: told the truth, and told it with an error.

    A block close to nominal, so that the first-order relations of docs/method.md §3.2 hold to
    better than 1 % (with 5° of misalignment and 300″ of η their products reach 2 %).
    """
    setup = MonteCarloSetup(noise=NoiseModel(sigma_ug=1e-6), sigma_phi_arcsec=0.0,
                            lambda_sigma_arcsec=0.0, delta_told_sigma_arcsec=0.0, g_sigma_ppm=0.0,
                            eta_arcsec=10.0, m_ppm=100.0, misalignment_max_deg=0.05)
    rng = np.random.default_rng(seed)
    truth = draw_truth(rng, setup)
    run = synthesize_run(truth, Plan.build('thesis'), rng, setup)
    options = EstimatorOptions(sigma_phi_arcsec=0.0)
    exact = estimation_error(estimate(run, options), truth)
    stand = run.stand
    if 'delta_arcsec' in told:
        stand = type(stand)(gamma=stand.gamma, delta=stand.delta + told['delta_arcsec'] * ARCSEC,
                            lambdas=stand.lambdas, g_ratio=stand.g_ratio)
    if 'lambda_1_arcsec' in told:
        stand = type(stand)(gamma=stand.gamma, delta=stand.delta,
                            lambdas=(told['lambda_1_arcsec'] * ARCSEC, 0.0),
                            g_ratio=stand.g_ratio)
    run.stand = stand
    return estimation_error(estimate(run, options), truth) - exact


def test_delta_error_moves_m_x_m_y_and_e_z_only():
    # observed: m_x, m_y within 4e-4 of ∓2.424, e_z within 1.3e-5 of 0.5, the rest ≤ 6.7e-4
    shift = told_error_shift(1, delta_arcsec=1.0)
    assert shift[INDEX['m_x']] == pytest.approx(-2.424, abs=2e-3)
    assert shift[INDEX['m_y']] == pytest.approx(+2.424, abs=2e-3)
    assert shift[INDEX['e_z']] == pytest.approx(0.5, abs=2e-4)
    rest = np.delete(np.abs(shift), [INDEX['m_x'], INDEX['m_y'], INDEX['e_z']])
    assert rest.max() < 3e-3


def test_lambda_error_moves_only_mounting_angles():
    # docs/method.md §3.2: de_x/dλ₁ = −0.707, de_y/dλ₁ = +0.707 (observed within 4e-4); the
    # intrinsic parameters move by 4.3e-5 at most
    shift = told_error_shift(2, lambda_1_arcsec=1.0)
    assert np.abs(shift[:18]).max() < 3e-4
    assert shift[INDEX['e_x']] == pytest.approx(-0.7071, abs=2e-3)
    assert shift[INDEX['e_y']] == pytest.approx(+0.7071, abs=2e-3)
    assert np.hypot(shift[INDEX['e_x']], shift[INDEX['e_y']]) == pytest.approx(1.0, abs=1e-5)


def test_priors_of_the_protocol_are_those_of_method_6_5():
    assert MonteCarloSetup().priors == Priors(lambda_sigma_arcsec=0.5, delta_sigma_arcsec=0.5,
                                              g_sigma_ppm=1.0)


def torsion_run(shape, seed=7):
    """Restricted-method run of the §7.2 torsion-bending truth (bacal_sim), nearly noise-free."""
    from bacal_core.model import specific_force_block
    from bacal_sim.physics import torsion_output
    from bacal_sim.scenario import TorsionConfig
    rng = np.random.default_rng(seed)
    setup = MonteCarloSetup(noise=NoiseModel(sigma_ug=0.01), sigma_phi_arcsec=0.0,
                            lambda_sigma_arcsec=0.0, delta_told_sigma_arcsec=0.0, g_sigma_ppm=0.0)
    truth = draw_truth(rng, setup)
    signs = np.array([1.0, -1.0, 1.0])
    torsion = TorsionConfig(True, shape, tuple(3.0 * signs), tuple(10.0 * signs),
                            tuple(10.0 * signs), tuple(2.0 * signs))
    p, stand = truth.params, truth.stand

    def output(phi, face):
        f = specific_force_block(phi, face, stand, p.R_n, p.e, p.beta, p.chi)
        return torsion_output(f, p, torsion, stand.g_ratio)

    run = synthesize_run(truth, Plan.build('thesis'), rng, setup, output=output)
    est = estimate(run, EstimatorOptions(sigma_phi_arcsec=0.0))
    return run, est


def test_orientation_dependent_truth_leaves_residual_third_harmonic():
    # docs/method.md §6.5 (iv) and §7.4: the quad torsion shape leaves 3φ residual power (up to
    # ≈ 1 μg on Z); the threshold shape is zero on the stand (all OA loads ≤ 0.5) and leaves
    # none: only the Ξ cocking remains, which is of degree 2 in φ (residual RMS 0.04-0.5 μg).
    from bacal_core.method.diagnostics import evaluate
    run, est = torsion_run('quad')
    quad = [h for h in evaluate(run, est).harmonics if h.order == 3]
    assert any(h.significant for h in quad)
    assert 0.2 < max(h.amplitude_ug for h in quad) < 1.5
    run, est = torsion_run('threshold')
    threshold = [h for h in evaluate(run, est).harmonics if h.order == 3]
    assert max(h.amplitude_ug for h in threshold) < 0.05
    assert 0.02 < np.sqrt(np.mean(est.residuals_ug ** 2)) < 0.5


def tumble_vs_restricted(enabled):
    """Return the ±10° RMS errors (restricted, tumble) per axis for the torsion truth."""
    from bacal_core.model import specific_force_block
    from bacal_core.validation.baseline import cap_error, fit_tumble, synthesize_tumble
    from bacal_sim.physics import torsion_output
    from bacal_sim.scenario import TorsionConfig
    rng = np.random.default_rng(12)
    setup = MonteCarloSetup(noise=NoiseModel(sigma_ug=1e-6), sigma_phi_arcsec=0.0,
                            lambda_sigma_arcsec=0.0, delta_told_sigma_arcsec=0.0, g_sigma_ppm=0.0,
                            misalignment_max_deg=1.0)
    truth = draw_truth(rng, setup)
    p, stand, g = truth.params, truth.stand, truth.stand.g_ratio
    torsion = TorsionConfig(enabled, 'threshold', (3.0, -3.0, 3.0), (10.0, -10.0, 10.0),
                            (10.0, -10.0, 10.0), (2.0, -2.0, 2.0))
    C_true = p.C_stand_block

    def block(f_O):
        return torsion_output(f_O, p, torsion, g)

    def output(phi, face):
        return block(specific_force_block(phi, face, stand, p.R_n, p.e, p.beta, p.chi))

    run = synthesize_run(truth, Plan.build('thesis'), rng, setup, output=output)
    est = estimate(run, EstimatorOptions(sigma_phi_arcsec=0.0))
    restricted = cap_error(est.params, est.C_stand_block, block, C_true, 10.0, g).rms_ug
    up, y = synthesize_tumble(block, C_true, g, rng, 0.0, 0.0)
    tumble_params, C_tumble = fit_tumble(up, y, g)
    tumble = cap_error(tumble_params, C_tumble, block, C_true, 10.0, g).rms_ug
    return restricted, tumble


def test_restricted_method_beats_the_classical_tumble_in_the_working_cap():
    # docs/method.md §7.4: with threshold torsion the classical 360° tumble (block x, y, z
    # in turn along a horizontal axis, 15° steps, error-free stand, 18 parameters + C_k by LM)
    # leaves ≈ 8 μg RMS on the horizontal channels in the ±10° cap; the restricted method
    # leaves ≈ 0.1 μg. Noise-free, one truth (observed 0.12 / 0.12 and 7.67 / 7.73 μg; with
    # noise and 100 truths: bench/full_sphere.md).
    restricted, tumble = tumble_vs_restricted(True)
    assert np.all(restricted[:2] < 0.25), restricted
    assert np.all((tumble[:2] > 7.0) & (tumble[:2] < 8.5)), tumble


def test_both_methods_are_exact_for_constant_coefficients():
    # observed 4.8e-7 μg (the 1e-6 μg dwell noise) and 2e-10 μg
    restricted, tumble = tumble_vs_restricted(False)
    assert np.all(restricted < 5e-6) and np.all(tumble < 1e-8), (restricted, tumble)
