"""The two-step estimator and its LM cross-check (docs/method.md §3.2, §4, §6.5)."""

import dataclasses
import math

import numpy as np
import numpy.typing as npt
import pytest

from bacal_core.geometry import exp_so3, log_so3
from bacal_core.method.crosscheck import estimate_lm
from bacal_core.method.solver import (estimate, EstimationError, EstimatorOptions,
                                      implausible, normal_covariance)
from bacal_core.model import generalized_coefficients, Parameters, predict, Stand
from bacal_core.parameters import (DRIFT_NAMES, INDEX, jump_names, N_PARAMETERS,
                                   PARAMETER_NAMES)
from bacal_core.run.dwell import Dwell, RunData
from bacal_core.run.plan import Plan
from bacal_core.uncertainty.covariance import NoiseModel
from bacal_core.uncertainty.design import predict_plan_accuracy, Timing
from bacal_core.units import ARCSEC, G0, UG

LOW = np.arange(-45.0, 45.0 + 1e-9, 15.0)
HIGH = LOW + 180.0
THESIS_PLAN = np.radians(np.r_[LOW, HIGH])
SYMMETRIC_PLAN = np.radians(np.r_[LOW, HIGH, HIGH[::-1], LOW[::-1]])
DWELL_S, SETTLE_S, REMOUNT_S = 200.0, 60.0, 1800.0


def vector_stand(v, **kw):
    t = v['truth']
    return Stand.from_report(gamma_deg=v['gamma_deg'], delta_arcsec=t['Delta'],
                             level_arcsec=(t['lambda_1'], t['lambda_2']),
                             g_local_mps2=v['G_local_over_g0'] * G0, **kw)


def vector_truth(v, R_n=None):
    return Parameters.from_report({n: v['truth'][n] for n in PARAMETER_NAMES}, R_n=R_n)


def simulate(truth, stand, seed, plan=THESIS_PLAN, sigma_ug=1.0, sigma_phi_arcsec=0.2,
             drift_ug_per_h=(0.0, 0.0, 0.0), jump_ug=(0.0, 0.0, 0.0), faces=(1, 2)):
    """Return the averaged dwells of a seeded run: y = predict(phi + dphi) + noise (+ drift)."""
    rng = np.random.default_rng(seed)
    cov = np.eye(3) * (sigma_ug * UG * G0) ** 2
    dwells, t = [], 0.0
    for face in faces:
        # per dwell: the angle noise, then the output noise (one stream, in dwell order)
        draws = [(rng.normal(), rng.normal(size=3)) for _ in plan]
        true_phi = np.asarray(plan) + np.array([d[0] for d in draws]) * sigma_phi_arcsec * ARCSEC
        clean = predict(true_phi, face, truth, stand)
        for phi, y0, (_, noise) in zip(plan, clean, draws):
            t_mid = t + SETTLE_S + DWELL_S / 2
            y = y0 + noise * sigma_ug * UG
            y = y + np.asarray(drift_ug_per_h) * UG * t_mid / 3600.0
            if face == 2:
                y = y + np.asarray(jump_ug) * UG
            dwells.append(Dwell(face=face, phi=phi, y=y * G0, cov=cov, t_start=t + SETTLE_S,
                                t_end=t + SETTLE_S + DWELL_S, phi_std=1e-7,
                                n_samples=int(DWELL_S)))
            t += SETTLE_S + DWELL_S
        t += REMOUNT_S
    return RunData(dwells, stand)


def vector_run(v, y_key=None):
    """Dwells at the vectors' plan: the file's rounded y_ug, or exact model outputs."""
    stand = vector_stand(v)
    truth = vector_truth(v)
    phi = np.radians(v['table_angles_deg'])
    cov = np.eye(3) * (UG * G0) ** 2
    dwells, t = [], 0.0
    for face in (1, 2):
        ys = (np.asarray(v['faces'][f'face{face}']['y_ug']) * UG if y_key == 'file'
              else predict(phi, face, truth, stand))
        for p, y in zip(phi, ys):
            dwells.append(Dwell(face=face, phi=p, y=y * G0, cov=cov, t_start=t,
                                t_end=t + DWELL_S))
            t += DWELL_S + SETTLE_S
    return RunData(dwells, stand)


def truth_report(v):
    return np.array([v['truth'][n] for n in PARAMETER_NAMES], dtype=float)


def test_recovers_the_vectors_truth_from_exact_outputs(method_vectors):
    est = estimate(vector_run(method_vectors))
    assert est.converged
    np.testing.assert_allclose(est.value, truth_report(method_vectors), rtol=0, atol=1e-6)
    assert est.chi2 < 1e-12


def test_recovers_the_vectors_truth_from_the_printed_outputs(method_vectors):
    """The file prints y to 1e-6 ug; that rounding bounds the recovery error of each parameter."""
    est = estimate(vector_run(method_vectors, 'file'), EstimatorOptions(kalman='information'))
    err = np.abs(est.value - truth_report(method_vectors))
    # worst case of the linear estimator's response to +-0.5e-6 ug on every output
    weights = np.zeros((len(est.jacobian),) * 2)
    for k, w in enumerate(est.noise_weights):
        weights[3 * k:3 * k + 3, 3 * k:3 * k + 3] = w
    gain = est.covariance @ est.jacobian.T @ weights
    bound = np.abs(gain).sum(axis=1) * 0.5e-6
    assert np.all(err <= bound[:24] + 1e-9), dict(zip(PARAMETER_NAMES, err / bound))
    assert np.max(err) < 2e-6
    np.testing.assert_allclose(np.delete(est.value, PARAMETER_NAMES.index('k_y')),
                               np.delete(truth_report(method_vectors),
                                         PARAMETER_NAMES.index('k_y')), rtol=0, atol=1e-6)


def test_estimate_fields_are_consistent(method_vectors):
    truth = vector_truth(method_vectors)
    run = simulate(truth, vector_stand(method_vectors), seed=11)
    est = estimate(run)
    n = len(run.dwells)
    assert est.names == list(PARAMETER_NAMES)
    assert est.residuals_ug.shape == (n, 3)
    assert est.jacobian.shape == (3 * n, 24)
    assert est.noise_weights.shape == (n, 3, 3)
    assert set(est.face_coefficients) == {1, 2}
    assert est.face_coefficients[1].shape == (15,)
    assert est.face_information[2].shape == (15, 15)
    assert est.dof == 3 * n - 24
    np.testing.assert_allclose(est.sigma, np.sqrt(np.diag(est.covariance)))
    r = est.residuals_ug
    assert est.chi2 == pytest.approx(np.einsum('ka,kab,kb->', r, est.noise_weights, r))
    np.testing.assert_allclose(est.predict_ug(run), np.array([d.y for d in run.dwells])
                               / (G0 * UG) - r, atol=1e-8)
    np.testing.assert_allclose(est.params.e, 0.0)
    np.testing.assert_allclose(est.C_stand_block, est.params.R_n)
    err = log_so3(est.C_stand_block.T @ truth.C_stand_block) / ARCSEC
    assert np.all(np.abs(err) < 4 * est.sigma[18:21])
    assert est.get('b_x') == est.value[0]
    with pytest.raises(KeyError, match="'d_x'"):
        est.get('d_x')


def random_axis(seed):
    axis = np.random.default_rng(seed).normal(size=3)
    return axis / np.linalg.norm(axis)


@pytest.mark.parametrize('angle_deg, seed', [(5.0, 1), (20.0, 2), (20.0, 3)])
def test_converges_from_nominal_within_five_iterations(method_vectors, angle_deg, seed):
    R = exp_so3(random_axis(seed) * math.radians(angle_deg))
    truth = vector_truth(method_vectors, R_n=R)
    est = estimate(simulate(truth, vector_stand(method_vectors), seed),
                   EstimatorOptions(initializer='nominal'))
    assert est.converged and not est.restarted
    assert len(est.iterations) <= 5
    z = (est.value[:18] - truth_report(method_vectors)[:18]) / est.sigma[:18]
    assert np.max(np.abs(z)) < 4.5
    err = log_so3(est.C_stand_block.T @ R @ exp_so3(truth.e)) / ARCSEC
    assert np.all(np.abs(err) < 4.5 * est.sigma[18:21])


@pytest.mark.parametrize('angle_deg, seed', [(20.0, 4), (60.0, 5), (60.0, 6)])
def test_converges_from_polar_within_three_iterations(method_vectors, angle_deg, seed):
    R = exp_so3(random_axis(seed) * math.radians(angle_deg))
    truth = vector_truth(method_vectors, R_n=R)
    est = estimate(simulate(truth, vector_stand(method_vectors), seed),
                   EstimatorOptions(initializer='polar'))
    assert est.converged and est.initializer == 'polar'
    assert len(est.iterations) <= 3
    z = (est.value[:18] - truth_report(method_vectors)[:18]) / est.sigma[:18]
    assert np.max(np.abs(z)) < 4.5
    # e is reported relative to the options' nominal R_n (identity): the full rotation
    np.testing.assert_allclose(exp_so3(est.value[18:21] * ARCSEC), est.C_stand_block,
                               atol=1e-12)


def test_divergence_falls_back_to_the_polar_initializer(method_vectors):
    R = exp_so3(random_axis(100) * math.radians(90.0))
    truth = vector_truth(method_vectors, R_n=R)
    run = simulate(truth, vector_stand(method_vectors), 0)
    est = estimate(run, EstimatorOptions(initializer='nominal'))
    assert est.restarted and est.initializer == 'polar' and est.converged
    chi2 = [it['chi2'] for it in est.iterations]
    assert any(b > a for a, b in zip(chi2, chi2[1:]))
    stuck = estimate(run, EstimatorOptions(initializer='nominal', fallback=False))
    assert not stuck.converged and not stuck.restarted


def test_the_mirror_solution_is_detected_and_left_for_the_polar_start(method_vectors):
    # A mounting 178° about z: from the nominal start the iteration converges to gains
    # 1 + m ≈ −1 on x and y with the rotation turned back by 180° (the same fit).
    R = exp_so3(np.array([0.0, 0.0, 1.0]) * math.radians(178.0))
    truth = vector_truth(method_vectors, R_n=R)
    run = simulate(truth, vector_stand(method_vectors), 0)
    mirror = estimate(run, EstimatorOptions(initializer='nominal', fallback=False))
    assert mirror.converged and mirror.get('m_x') < -1.9e6 and mirror.get('m_y') < -1.9e6
    found = implausible(mirror.names, mirror.value)
    assert [f.split(' =')[0] for f in found] == ['m_x', 'm_y']
    assert found[0].endswith('gain 1 + m ≤ 0, the mirror solution')
    est = estimate(run, EstimatorOptions(initializer='nominal'))
    assert est.restarted and est.initializer == 'polar' and est.converged
    assert est.restart_reason.startswith('m_x = -2000')
    assert implausible(est.names, est.value) == []
    z = (est.value[:18] - truth_report(method_vectors)[:18]) / est.sigma[:18]
    assert np.max(np.abs(z)) < 4.5


def test_implausible_names_each_value_beyond_its_limit():
    names = list(PARAMETER_NAMES)
    value = np.zeros(len(names))
    value[INDEX['m_z']] = 2e4
    value[INDEX['k_xy']] = -3e4
    assert implausible(names, value) == ['m_z = 20000 ppm: beyond ±10000 ppm',
                                         'k_xy = -30000 ug/g2: beyond ±10000 ug/g2']


@pytest.mark.parametrize('seed, options', [
    (21, {}),
    (22, {'kalman': 'filterpy', 'initializer': 'nominal'}),
    (23, {'drift': True}),
    (24, {'chi_mode': 'fixed'}),
])
def test_two_step_equals_lm(method_vectors, seed, options):
    stand = vector_stand(method_vectors, chi_arcsec=8.0)
    truth = vector_truth(method_vectors, R_n=exp_so3(random_axis(seed) * math.radians(3.0)))
    run = simulate(truth, stand, seed, plan=SYMMETRIC_PLAN if options.get('drift') else
                   THESIS_PLAN, drift_ug_per_h=(1.0, -1.0, 0.5))
    opts = EstimatorOptions(**options)
    two = estimate(run, opts)
    lm = estimate_lm(run, opts)
    assert two.converged and lm.converged
    assert two.names == lm.names
    free = two.free
    # observed: max |two-step - LM| / sigma 2.2e-5 (seeds 21, 24: the unmodelled drift), 1e-6
    # and 2e-9 (seeds 22, 23); sigma within 1.6e-9, chi2 within 6e-11 (docs/method.md §4.7)
    np.testing.assert_array_less(np.abs(two.value - lm.value)[free] / two.sigma[free], 1e-4)
    np.testing.assert_allclose(two.sigma, lm.sigma, rtol=1e-8)
    assert two.chi2 == pytest.approx(lm.chi2, rel=1e-9)


def test_filterpy_and_information_steps_give_the_same_estimate(method_vectors):
    run = simulate(vector_truth(method_vectors), vector_stand(method_vectors), 31)
    kf = estimate(run, EstimatorOptions(kalman='filterpy'))
    info = estimate(run, EstimatorOptions(kalman='information'))
    np.testing.assert_array_less(np.abs(kf.value - info.value) / info.sigma, 1e-6)
    for face in (1, 2):
        np.testing.assert_allclose(kf.face_coefficients[face], info.face_coefficients[face],
                                   rtol=0, atol=1e-6)


def noise_free(v, stand_truth, stand_told, R_n=None):
    truth = vector_truth(v, R_n)
    run = simulate(truth, stand_truth, 0, sigma_ug=1.0, sigma_phi_arcsec=0.0)
    clean = [dataclasses.replace(d, y=predict([d.phi], d.face, truth, stand_truth)[0] * G0)
             for d in run.dwells]
    return estimate(RunData(clean, stand_told))


def test_delta_mistold_moves_scale_factors_and_azimuth_only(method_vectors):
    """Section 3.2: dm_x = -c/(2s) dDelta, dm_y = +s/(2c) dDelta, de_z = dDelta/2."""
    stand = vector_stand(method_vectors)
    told = dataclasses.replace(stand, delta=stand.delta + 1.0 * ARCSEC)
    base = noise_free(method_vectors, stand, stand)
    moved = noise_free(method_vectors, stand, told)
    d = dict(zip(PARAMETER_NAMES, moved.value - base.value))
    k = 0.5 * ARCSEC / 1e-6
    # observed at the vectors' block: m_x, m_y within 3.3e-5 relative, e_z within 1.9e-4,
    # every other parameter within 1.8e-3 (second order in the block's raw errors)
    assert d['m_x'] == pytest.approx(-k, rel=2e-4)
    assert d['m_y'] == pytest.approx(+k, rel=2e-4)
    assert d['m_x'] == pytest.approx(-2.42, abs=0.005)
    assert d['e_z'] == pytest.approx(0.5, rel=1e-3)
    others = [n for n in PARAMETER_NAMES if n not in ('m_x', 'm_y', 'e_z')]
    assert max(abs(d[n]) for n in others) < 5e-3


def test_lambda_injected_alone_moves_only_mounting_angles(method_vectors):
    stand = vector_stand(method_vectors)
    tilted = dataclasses.replace(stand, lambdas=(1.0 * ARCSEC, -0.7 * ARCSEC))
    base = noise_free(method_vectors, stand, stand)
    moved = noise_free(method_vectors, tilted, stand)
    d = dict(zip(PARAMETER_NAMES, moved.value - base.value))
    mounting = ('e_x', 'e_y', 'e_z', 'beta_x', 'beta_y')
    # observed: 8.9e-5 at most on the intrinsic parameters and chi
    assert max(abs(d[n]) for n in PARAMETER_NAMES if n not in mounting) < 5e-4
    # the estimator absorbs the untold lambda_1 as a rotation about the axis, (c, -s, 0) in F1:
    # section 3.2's de_x/dlambda_1 = -0.707 for a told lambda, here the told error is -lambda.
    # Face 2 turns about its own axis direction (c, s, 0) in F2 by lambda_2, and beta is face 2
    # against face 1: d beta = lambda_2 (c, s) - d e_xy. Observed within 7e-4 of first order.
    s = c = math.sqrt(0.5)
    l1, l2 = 1.0, -0.7
    assert d['e_x'] == pytest.approx(+c * l1, abs=2e-3)
    assert d['e_y'] == pytest.approx(-s * l1, abs=2e-3)
    assert d['e_z'] == pytest.approx(0.0, abs=5e-4)
    assert d['beta_x'] == pytest.approx(c * l2 - c * l1, abs=2e-3)
    assert d['beta_y'] == pytest.approx(s * l2 + s * l1, abs=2e-3)


#: Seeded runs of the drift test: a standard deviation of this many standard normals has a
#: standard error of 1 / sqrt(2 * DRIFT_RUNS) = 0.071.
DRIFT_RUNS = 100


def drift_batch(v, drift_option, runs=DRIFT_RUNS):
    stand = vector_stand(v)
    truth = vector_truth(v)
    rate = np.array([3.0, -2.0, 5.0])
    z = []
    for seed in range(runs):
        run = simulate(truth, stand, 200 + seed, plan=SYMMETRIC_PLAN, drift_ug_per_h=rate)
        est = estimate(run, EstimatorOptions(drift=drift_option, kalman='information'))
        expect = truth_report(v)
        expect[:3] += rate * est.t_ref / 3600.0  # biases at the drift reference time
        if drift_option:
            expect = np.r_[expect, rate]
        z.append((est.value - expect) / est.sigma)
    return est, np.array(z)


def test_drift_option_recovers_drift_and_keeps_biases_unbiased(method_vectors):
    est, z = drift_batch(method_vectors, True)
    assert est.names[24:] == list(DRIFT_NAMES)
    assert est.face_coefficients[1].shape == (18,)
    n = len(z)
    # each of the 27 x DRIFT_RUNS errors within 4.5 sigma (observed 3.0); per parameter the
    # batch mean within 3.5 standard errors (observed 2.5) and the spread within 3.5 standard
    # errors of 1 (observed 0.88-1.08 over the 27 parameters)
    assert np.max(np.abs(z)) < 4.5
    assert np.all(np.abs(z.mean(axis=0)) < 3.5 / math.sqrt(n))
    spread = z.std(axis=0, ddof=1)
    assert np.all(np.abs(spread - 1.0) < 3.5 / math.sqrt(2 * n)), spread
    # the drift sigma is the design tool's for this schedule (observed within 4e-5 relative);
    # docs/method.md §3.2: about 0.1-0.25 ug/h at sigma_a = 1 ug
    acc = predict_plan_accuracy(Plan.build('time_symmetric'), DWELL_S, NoiseModel(sigma_ug=1.0),
                                0.2, stand=vector_stand(method_vectors), drift=True,
                                timing=Timing(SETTLE_S, REMOUNT_S))
    cov = acc.covariance
    predicted = [cov.sigma_noise[cov.names.index(name)] for name in DRIFT_NAMES]
    np.testing.assert_allclose(est.sigma[24:], predicted, rtol=1e-3)


def test_unmodelled_drift_biases_the_biases(method_vectors):
    _, z = drift_batch(method_vectors, False, runs=6)
    idx = [PARAMETER_NAMES.index(n) for n in ('b_x', 'b_y', 'chi')]
    assert np.all(np.abs(z[:, idx].mean(axis=0)) > 3.0)


def test_chi_fixed_estimates_face_bias_jumps(method_vectors):
    stand = vector_stand(method_vectors, chi_arcsec=method_vectors['truth']['chi'])
    truth = vector_truth(method_vectors)
    jump = np.array([3.0, -4.0, 2.0])
    z = []
    for seed in range(12):
        run = simulate(truth, stand, 300 + seed, jump_ug=jump)
        est = estimate(run, EstimatorOptions(chi_mode='fixed'))
        assert est.converged
        z.append((est.value[24:] - jump) / est.sigma[24:])
    assert est.names[24:] == list(jump_names(2))
    assert est.get('chi') == pytest.approx(method_vectors['truth']['chi'], abs=1e-9)
    assert est.sigma[PARAMETER_NAMES.index('chi')] == 0.0
    assert not est.free[PARAMETER_NAMES.index('chi')]
    z = np.array(z)
    assert np.max(np.abs(z)) < 4.5
    assert np.all(np.abs(z.mean(axis=0)) < 3.0 / math.sqrt(len(z)) * 1.2)


# --- one test per failure mode -------------------------------------------------------------

@pytest.fixture
def good_run(method_vectors):
    return simulate(vector_truth(method_vectors), vector_stand(method_vectors), 41)


def test_error_too_few_distinct_angles(good_run):
    keep = np.radians([-45.0, 0.0, 45.0, 180.0])
    dwells = [d for d in good_run.dwells
              if d.face == 2 or np.min(np.abs(d.phi - keep)) < 1e-9]
    dwells += [dataclasses.replace(d, t_start=d.t_start + 1.0, t_end=d.t_end + 1.0)
               for d in dwells if d.face == 1]  # repeated angles do not count
    with pytest.raises(EstimationError,
                       match='too few distinct table angles on face 1: 4 .need at least 5'):
        estimate(RunData(dwells, good_run.stand))


def test_error_face_missing(good_run):
    with pytest.raises(EstimationError, match=r'face 2 is missing: no dwells on face 2'):
        estimate(RunData(good_run.face(1), good_run.stand))


def test_error_nan_input(good_run):
    d = good_run.dwells[3]
    object.__setattr__(d, 'y', np.array([d.y[0], math.nan, d.y[2]]))
    with pytest.raises(EstimationError, match='NaN input: dwell 3 has non-finite y'):
        estimate(good_run)


def test_error_nan_option(good_run):
    with pytest.raises(EstimationError, match='options.sigma_phi_arcsec must be finite'):
        estimate(good_run, EstimatorOptions(sigma_phi_arcsec=math.nan))


def test_error_singular_design_gamma_zero(method_vectors):
    stand = Stand(gamma=0.0, delta=0.0, g_ratio=method_vectors['G_local_over_g0'])
    run = simulate(vector_truth(method_vectors), stand, 42)
    # From nominal: the polar initializer already fails on the singular gain matrix. At the
    # nominal start the rank is the structural 15 of docs/method.md §1.5.
    with pytest.raises(EstimationError, match=r'singular design: rank 15 of 24 unknowns; the '
                       r'data carry no information on m_x, k_x, k_xy, k_xz, k_yx, k_zx'):
        estimate(run, EstimatorOptions(initializer='nominal'))


def test_error_singular_design_gamma_ninety(method_vectors):
    # cos(90°) is 6e-17, not 0: the columns of what Y never sees are round-off, not information.
    stand = Stand(gamma=math.pi / 2, delta=0.0, g_ratio=method_vectors['G_local_over_g0'])
    run = simulate(vector_truth(method_vectors), stand, 42)
    with pytest.raises(EstimationError, match=r'singular design: rank 16 of 24 unknowns; the '
                       r'data carry no information on m_y, k_y, k_xy, k_yx, k_yz, k_zy'):
        estimate(run, EstimatorOptions(initializer='nominal'))


def test_error_singular_design_names_the_combination(method_vectors):
    """Bias jumps with chi estimated (section 3.1): rank 26 of 27, the b_y/chi/jump mix."""
    stand = vector_stand(method_vectors, chi_arcsec=8.0)
    run = simulate(vector_truth(method_vectors), stand, 43)
    est = estimate(run, EstimatorOptions(chi_mode='fixed'))
    free = est.jacobian[:, est.free]
    assert normal_covariance(free, est.noise_weights, [n for n in est.names if n != 'chi']) \
        == pytest.approx(est.covariance[np.ix_(est.free, est.free)])
    with pytest.raises(EstimationError, match=r'singular design: rank 26 of 27 unknowns; '
                       r'unobservable combination of (?=.*chi)(?=.*jump2_b_y)(?=.*b_y)'):
        normal_covariance(est.jacobian, est.noise_weights, est.names)


def test_error_chi_fixed_without_known_chi(good_run):
    with pytest.raises(EstimationError, match="chi_mode 'fixed' needs stand.chi_known"):
        estimate(good_run, EstimatorOptions(chi_mode='fixed'))


def test_error_bad_option_names(good_run):
    with pytest.raises(EstimationError, match="options.initializer must be one of .* 'best'"):
        estimate(good_run, EstimatorOptions(initializer='best'))
    with pytest.raises(EstimationError, match="options.drift must be True or False, got 'yes'"):
        estimate(good_run, EstimatorOptions(drift='yes'))
    with pytest.raises(EstimationError, match='options.R_n must be a rotation matrix'):
        estimate(good_run, EstimatorOptions(R_n=np.diag([1.0, 1.0, -1.0])))


def test_error_dwell_on_an_unmodelled_face(good_run):
    extra = dataclasses.replace(good_run.dwells[0], face=3)
    with pytest.raises(EstimationError, match=r'dwell 28 is on face 3, but the stand models'):
        estimate(RunData(good_run.dwells + [extra], good_run.stand))


def test_noise_only_nees_over_random_truths():
    """Section 6.5 truths with the stand told exactly: NEES ~ chi^2(24), <= 5 iterations."""
    rng = np.random.default_rng(2026)
    runs, nees = 40, []
    sd = np.r_[[1000.0] * 3, [1000.0] * 3, [300.0] * 3, [30.0] * 9, [0.0] * 3, [20.0] * 3]
    for seed in range(runs):
        stand = Stand(delta=rng.normal() * 30 * ARCSEC, g_ratio=1.0012)
        R = exp_so3(random_axis(500 + seed) * math.radians(rng.uniform(0.0, 5.0)))
        report = dict(zip(PARAMETER_NAMES, rng.normal(size=24) * sd))
        truth = Parameters.from_report(report, R_n=R)
        est = estimate(simulate(truth, stand, 600 + seed))
        assert est.converged and len(est.iterations) <= 5
        err = est.value - np.array([report[n] for n in PARAMETER_NAMES])
        err[18:21] = log_so3(R.T @ est.C_stand_block) / ARCSEC  # estimate minus truth
        nees.append(err @ np.linalg.solve(est.covariance, err))
    # mean of chi^2(24): 24 +- 3 standard errors sqrt(2 * 24 / runs)
    assert abs(np.mean(nees) - 24.0) < 3.0 * math.sqrt(48.0 / runs)


def first_order_solution(coefficients: dict[int, npt.ArrayLike], stand: Stand) -> Parameters:
    """
    Solve step (b) in closed form to first order (section 4.5, b1), for R_n = I.

    Each redundant pair is averaged with equal weight. The result is accurate to second order
    in the small quantities (about 1 ppm / 0.1" / 0.1 ug for raw-block sizes); production uses
    the weighted exact solve of `estimate`. Here it cross-checks the exact map (2.2).

    Parameters
    ----------
    coefficients : dict int -> (3, 5) array_like
        Generalized coefficients C^j of faces 1 and 2, g0 units, rows x, y, z, columns
        1, sin phi, cos phi, sin 2phi, cos 2phi.
    stand : Stand
        gamma, Delta, lambdas and G are used.

    Returns
    -------
    params : Parameters
        First-order solution, with R_n = I.

    """
    try:
        C1, C2 = (np.asarray(coefficients[j], dtype=float) for j in (1, 2))
    except KeyError as exc:
        raise EstimationError(f'coefficients of face {exc.args[0]} are missing') from None
    for j, cj in ((1, C1), (2, C2)):
        if cj.shape != (3, 5) or not np.all(np.isfinite(cj)):
            raise EstimationError(f'coefficients[{j}] must be finite with shape (3, 5), '
                                  f'got {cj.tolist()}')
    g, s, c = stand.g_ratio, math.sin(stand.gamma), math.cos(stand.gamma)
    if s * c < 1e-9:
        raise EstimationError(f'singular design: gamma = {stand.gamma!r} rad leaves X or Y '
                              'without gravity')
    delta, (l1, l2) = stand.delta, stand.lambdas
    x, y, z = 0, 1, 2
    const, sin1, cos1, sin2, cos2 = range(5)
    v = np.zeros(N_PARAMETERS)

    def put(name: str, value: float) -> float:
        v[INDEX[name]] = value
        return value

    put('m_z', (C1[z, cos1] + C2[z, cos1]) / (2 * g) - 1)
    put('k_z', (C1[z, cos2] + C2[z, cos2]) / g ** 2)
    put('b_z', 0.5 * (C1[z, const] - C1[z, cos2] + C2[z, const] - C2[z, cos2]))
    put('k_zx', (C1[z, sin2] - C2[z, sin2]) / (g * g * s))
    put('k_zy', (C1[z, sin2] + C2[z, sin2]) / (g * g * c))
    put('k_xz', (C1[x, sin2] - C2[x, sin2]) / (g * g * s))
    put('k_yz', (C1[y, sin2] + C2[y, sin2]) / (g * g * c))
    put('k_x', -(C1[x, cos2] + C2[x, cos2]) / (g * g * s * s))
    put('k_xy', -(C1[x, cos2] - C2[x, cos2]) / (g * g * s * c))
    put('k_y', -(C1[y, cos2] + C2[y, cos2]) / (g * g * c * c))
    put('k_yx', -(C1[y, cos2] - C2[y, cos2]) / (g * g * s * c))
    d1, d2 = C1[y, const] + C1[y, cos2], C2[y, const] + C2[y, cos2]
    put('b_y', (d1 + d2) / 2)
    chi = put('chi', (d2 - d1) / (2 * g * s))
    put('b_x', 0.5 * (C1[x, const] + C1[x, cos2] + C2[x, const] + C2[x, cos2]) - g * c * chi)
    s1x, s2x, s1y, s2y = C1[x, sin1], C2[x, sin1], C1[y, sin1], C2[y, sin1]
    alpha = (s1x + s2x) / (2 * g * c) + delta / 2
    zeta = (s2y - s1y) / (2 * g * s) + delta / 2
    put('e_z', (alpha + zeta) / 2)
    put('eta_xy', zeta - alpha)
    put('m_x', (s1x - s2x - g * c * delta) / (2 * g * s) - 1)
    put('m_y', (s1y + s2y + g * s * delta) / (2 * g * c) - 1)
    u, w = C1[x, cos1] / g - s * l1, C1[y, cos1] / g - c * l1
    u2, w2 = C2[x, cos1] / g + s * l2, C2[y, cos1] / g - c * l2
    one = -(C1[z, sin1] / g + l1) - c * w - s * u
    two = C2[z, sin1] / g + l2 + c * w2 - s * u2
    eta_xz = put('eta_xz', (one + two) / (2 * s))
    eta_yz = put('eta_yz', (one - two) / (2 * c))
    e_y = put('e_y', -u - eta_xz / 2)
    e_x = put('e_x', w + eta_yz / 2)
    put('beta_y', -u2 - eta_xz / 2 - e_y)
    put('beta_x', w2 + eta_yz / 2 - e_x)
    return Parameters(v)


def test_first_order_closed_form_agrees_to_second_order(method_vectors):
    """Section 4.5 (b1) inverts the section 2.3 table; its error shrinks as the square."""
    stand = vector_stand(method_vectors)
    truth = vector_truth(method_vectors)
    errors = []
    for scale in (1.0, 0.1):
        p = Parameters(truth.vector * scale)
        coeffs = {j: generalized_coefficients(j, p, stand) for j in (1, 2)}
        got = first_order_solution(coeffs, stand)
        errors.append(np.abs(np.array(list(got.report().values()))
                             - np.array(list(p.report().values()))))
    assert np.max(errors[0]) < 1.0  # ug, ppm, arcsec, ug/g2
    assert np.max(errors[1]) < 0.02 * np.max(errors[0])
    with pytest.raises(EstimationError, match='coefficients of face 2 are missing'):
        first_order_solution({1: np.zeros((3, 5))}, stand)
