"""The dwell noise model of a run: pooled white noise, flicker floor from the run, honest σ."""

from dataclasses import replace

import numpy as np
import numpy.testing as npt
import pytest

from bacal_core.method.noise import (dwell_correlation, estimate_noise, ESTIMATED,
                                     NoiseEstimateError, STAND_FILE, weigh)
from bacal_core.method.solver import estimate, rebase
from bacal_core.run.dwell import RunData
from bacal_core.run.plan import Plan
from bacal_core.uncertainty.covariance import covariance_at, NoiseModel, output_slope, Priors
from bacal_core.units import ARCSEC, G0, UG
from bacal_core.validation.montecarlo import (draw_truth, estimation_error, MonteCarloSetup,
                                              synthesize_run)

WINDOWS = 200
WINDOW_UG = 10.0  # σ of one 1 s window mean: N = 10 ug √s
PLAN = Plan.build('thesis')


def simulated(seed: int, floor_ug: float):
    """Return (run with scatter-based dwell covariances, truth, setup) of one seeded run.

    Each dwell mean carries white noise of N²/T (T = 200 windows of 1 s) plus a floor draw of
    B² and the table's 0.2″ per position; its covariance is what the scatter of 200 windows
    shows: (σ_w²/n) χ²(n − 1)/(n − 1) per channel, no floor.
    """
    setup = MonteCarloSetup(lambda_sigma_arcsec=0.0, delta_told_sigma_arcsec=0.0,
                            g_sigma_ppm=0.0,
                            noise=NoiseModel(density_ug_rt_s=WINDOW_UG, floor_ug=floor_ug))
    rng = np.random.default_rng(seed)
    truth = draw_truth(rng, setup)
    run = synthesize_run(truth, PLAN, rng, setup)
    white = (WINDOW_UG * UG * G0) ** 2 / WINDOWS
    dwells = [replace(d, n_samples=WINDOWS,
                      cov=np.diag(white * rng.chisquare(WINDOWS - 1, 3) / (WINDOWS - 1)))
              for d in run.dwells]
    return RunData(dwells, run.stand, {}), truth, setup


def test_the_white_part_is_pooled_over_the_dwells_weighted_by_their_degrees_of_freedom():
    run, _, _ = simulated(1, 0.0)
    dwells = [replace(d, n_samples=n, cov=np.eye(3) * v * (G0 * UG) ** 2 / n)
              for d, n, v in zip(run.dwells, [10, 30] * 14, [4.0, 1.0] * 14)]
    noise = estimate_noise(RunData(dwells, run.stand), 0.2, floor_ug=0.0)
    pooled = (9 * 4.0 + 29 * 1.0) / 38
    npt.assert_allclose(noise.window_cov_ug2, pooled * np.eye(3), rtol=1e-12)
    assert noise.window_dof == 14 * 38
    npt.assert_allclose(noise.dwell_cov_ug2(10), pooled / 10 * np.eye(3), rtol=1e-12)


def test_a_floor_from_the_stand_file_is_used_as_given_and_said_so():
    run, _, _ = simulated(2, 0.7)
    weighted, prov = weigh(run, 0.2, floor_ug=0.3)
    assert prov['noise_floor_ug'] == 0.3 and prov['noise_floor_source'] == STAND_FILE
    white = np.mean([np.diag(d.cov).mean() * d.n_samples for d in run.dwells]) / WINDOWS
    for d in weighted.dwells:
        assert np.diag(d.cov).mean() == pytest.approx(white + (0.3 * UG * G0) ** 2, rel=0.02)
    npt.assert_array_equal([d.y for d in weighted.dwells], [d.y for d in run.dwells])
    assert prov['white_noise_ug_rt_s'] == pytest.approx([WINDOW_UG] * 3, rel=0.02)


@pytest.mark.parametrize('floor_ug, tol', [(0.0, 0.0), (0.5, 0.1), (1.0, 0.18)])
def test_the_estimated_floor_follows_the_simulated_one(floor_ug, tol):
    values = []
    for seed in range(30):
        run, _, _ = simulated(100 + seed, floor_ug)
        noise = estimate_noise(run, 0.2)
        assert noise.source == ESTIMATED and noise.floor_dof == 2 * (3 * 14 - 15)
        values.append(noise.floor_ug ** 2)
    # 54 residual degrees of freedom: B² is known to ±0.18 ug² per run at B = 0.5 ug, ±0.33
    # at 1 ug; ``tol`` is 3 standard errors of the 30-run mean. Without flicker half the runs
    # find none and the mean is the small positive part of the scatter.
    if floor_ug == 0.0:
        assert np.mean(values) < 0.1 and np.median(values) < 0.04
    else:
        assert np.mean(values) == pytest.approx(floor_ug ** 2, abs=tol)


@pytest.mark.parametrize('floor_ug', [0.0, 0.8])
def test_the_reported_sigma_is_honest_with_and_without_flicker(floor_ug):
    nees, ratio = [], []
    for seed in range(25):
        run, truth, setup = simulated(300 + seed, floor_ug)
        weighted, _ = weigh(run, setup.sigma_phi_arcsec)
        est = estimate(weighted, setup.options())
        err = estimation_error(est, truth)
        P = est.covariance[:24, :24]
        nees.append(float(err @ np.linalg.solve(P, err)))
        params = rebase(truth.params)
        phi = np.array([d.phi for d in run.dwells])
        face = np.array([d.face for d in run.dwells])
        slope = output_slope(phi, face, params, truth.stand)
        R = (WINDOW_UG ** 2 / WINDOWS + floor_ug ** 2) * np.eye(3) + \
            (setup.sigma_phi_arcsec * ARCSEC) ** 2 * np.einsum('ki,kj->kij', slope, slope)
        crlb = covariance_at(phi, face, R, params, truth.stand, Priors(0.0, 0.0, 0.0))
        ratio.append(est.sigma[:24] / crlb.sigma_noise)
    # 25 runs: the mean NEES of 24 has a standard error of about 1.4.
    assert 20.0 < np.mean(nees) < 28.5
    assert 0.92 < np.mean(ratio) < 1.08


def test_a_run_without_windows_to_pool_is_refused_with_the_reason():
    run, _, _ = simulated(3, 0.0)
    one = RunData([replace(d, n_samples=1) for d in run.dwells], run.stand)
    with pytest.raises(NoiseEstimateError, match='no dwell averages 2 or more windows'):
        estimate_noise(one, 0.2)


@pytest.mark.parametrize('kw, match', [({'floor_ug': -0.1}, 'noise_floor_ug must be finite'),
                                       ({'sigma_phi_arcsec': float('nan')},
                                        'sigma_phi_arcsec must be finite')])
def test_bad_noise_inputs_are_refused_by_name(kw, match):
    run, _, _ = simulated(4, 0.0)
    args = {'sigma_phi_arcsec': 0.2, **kw}
    with pytest.raises(NoiseEstimateError, match=match):
        estimate_noise(run, **args)


def test_an_empty_run_is_passed_on_for_the_estimator_to_name_what_is_missing():
    run, _, _ = simulated(5, 0.0)
    empty = RunData([], run.stand)
    assert weigh(empty, 0.2) == (empty, {})


def correlated(seed: int, floor_ug: float, rho: float):
    """Return the run of `simulated` without its floor and with an AR(1) floor along each face.

    The floor of consecutive dwells of one face (in time order) has correlation ``rho``, its
    marginal σ is ``floor_ug`` per channel; the faces are independent.
    """
    run, truth, setup = simulated(seed, 0.0)
    rng = np.random.default_rng(10_000 + seed)
    last: dict[int, np.ndarray] = {}
    dwells = []
    for d in sorted(run.dwells, key=lambda d: (d.face, d.t_start)):
        draw = rng.normal(0.0, floor_ug, 3)
        floor = draw if d.face not in last else rho * last[d.face] + np.sqrt(1 - rho ** 2) * draw
        last[d.face] = floor
        dwells.append(replace(d, y=d.y + floor * UG * G0))
    return RunData(sorted(dwells, key=lambda d: d.t_start), run.stand, {}), truth, setup


def _nees_with_and_without_correlation(floor_ug: float, rho: float, runs: int = 40):
    independent, dependent, applied, ratio = [], [], [], []
    for seed in range(runs):
        run, truth, setup = correlated(500 + seed, floor_ug, rho)
        weighted, _ = weigh(run, setup.sigma_phi_arcsec)
        est = estimate(weighted, setup.options())
        corr = dwell_correlation(weighted, est)
        err = estimation_error(est, truth)
        P, Pc = est.covariance[:24, :24], corr.covariance[:24, :24]
        independent.append(float(err @ np.linalg.solve(P, err)))
        dependent.append(float(err @ np.linalg.solve(Pc, err)))
        applied.append(corr.applied)
        ratio.append(float(np.mean(np.sqrt(np.diag(Pc) / np.diag(P)))))
    return np.mean(independent), np.mean(dependent), np.mean(applied), np.mean(ratio)


def test_dwells_correlated_by_a_slow_floor_widen_the_sigma_towards_the_actual_error():
    # ρ = 0.6 between neighbours, B = 1 ug against 0.7 ug of white noise per dwell: treated as
    # independent the 28 dwells give NEES 54 instead of 24; seen in the residuals, 37. The test
    # finds the dependence in 17 of the 40 runs (28 dwells know c_1 to ~40 % of a dwell's
    # variance) and widens σ by 35 % on average over all 40.
    independent, dependent, applied, ratio = _nees_with_and_without_correlation(1.0, 0.6)
    assert independent > 45.0
    assert dependent < 0.75 * independent
    assert 0.3 <= applied and ratio > 1.2


def test_independent_dwells_keep_the_covariance_they_were_weighted_with():
    # the test of independence at 95 %: about 2 runs in 40 reject it by chance
    independent, dependent, applied, ratio = _nees_with_and_without_correlation(0.0, 0.0)
    assert applied <= 0.15
    assert ratio == pytest.approx(1.0, abs=0.03)
    assert abs(dependent - independent) < 2.0


def test_the_correlation_is_stated_and_its_bad_arguments_refused():
    run, _, setup = simulated(6, 0.0)
    weighted, _ = weigh(run, setup.sigma_phi_arcsec)
    est = estimate(weighted, setup.options())
    corr = dwell_correlation(weighted, est)
    entry = corr.provenance()['dwell_correlation']
    assert entry['lag_pairs'] == [2 * 13, 2 * 12] and entry['threshold'] == pytest.approx(7.815)
    assert entry['applied'] == (entry['wald'] >= entry['threshold'])
    with pytest.raises(NoiseEstimateError, match='lags must be >= 0, got -1'):
        dwell_correlation(weighted, est, lags=-1)
    with pytest.raises(NoiseEstimateError, match=r'level must be in \(0, 1\), got 1.5'):
        dwell_correlation(weighted, est, level=1.5)
