"""Tests of the covariance and consider terms, mostly through the plan design tool.

The reference numbers are docs/method.md §6.4 (thesis design) and §1.5 (γ = 45° row); the
sensitivities are docs/method.md §3.2 and §6.5 tests (i), (ii).
"""

import math

import numpy as np
import pytest

from bacal_core.model import Parameters, Stand
from bacal_core.parameters import INDEX, PARAMETER_NAMES
from bacal_core.run.plan import Plan, PlanPosition
from bacal_core.uncertainty.covariance import (consider_jacobian, covariance_at, CovarianceError,
                                               NoiseModel, observation_jacobian, Priors)
from bacal_core.uncertainty.design import predict_plan_accuracy, Systematics, Timing
from bacal_core.units import ARCSEC, UG


@pytest.fixture(scope='module')
def thesis():
    return predict_plan_accuracy(Plan.build('thesis'))


# label -> (max ±10°, max ±45°) in μg, docs/method.md §6.4.
SECTION_6_4 = {'noise only': (0.68, 1.10), '+ lambda': (1.84, 1.87), '+ Delta': (0.73, 1.52),
               '+ G': (1.07, 1.31), 'all': (1.85, 2.05)}


@pytest.mark.parametrize('label', list(SECTION_6_4))
def test_reproduces_method_6_4_contributions(thesis, label):
    row = thesis.envelope[label]
    assert row[10.0].worst_ug == pytest.approx(SECTION_6_4[label][0], abs=0.03)
    assert row[45.0].worst_ug == pytest.approx(SECTION_6_4[label][1], abs=0.03)


def test_reproduces_method_1_5_per_axis_row(thesis):
    all_ = thesis.envelope['all']
    np.testing.assert_allclose(all_[10.0].max_ug, [1.8, 1.8, 1.1], atol=0.06)
    np.testing.assert_allclose(all_[45.0].max_ug, [2.0, 2.1, 2.0], atol=0.06)


def test_crlb_matches_method_5_4_column(thesis):
    s = dict(zip(thesis.covariance.names, thesis.covariance.sigma))
    # The column's ranges are these parameters' values, each within the rounding of its figure.
    assert s['b_x'] == pytest.approx(0.57, abs=0.005)
    assert s['b_y'] == pytest.approx(0.34, abs=0.005)
    assert s['b_z'] == pytest.approx(0.9, abs=0.05)
    assert s['m_x'] == pytest.approx(1.7, abs=0.05) and s['m_y'] == pytest.approx(1.7, abs=0.05)
    assert s['m_z'] == pytest.approx(1.0, abs=0.05)
    assert s['eta_xy'] == pytest.approx(0.19, abs=0.005)
    assert s['eta_xz'] == pytest.approx(0.14, abs=0.005)
    assert s['eta_yz'] == pytest.approx(0.14, abs=0.005)
    expected_k = {'k_x': 2.3, 'k_y': 2.2, 'k_z': 1.1, 'k_xy': 1.4, 'k_yx': 2.3}
    assert {n: s[n] for n in expected_k} == pytest.approx(expected_k, abs=0.05)
    assert all(s[n] == pytest.approx(0.8, abs=0.05) for n in ('k_xz', 'k_yz', 'k_zx', 'k_zy'))
    assert s['e_x'] == pytest.approx(0.37, abs=0.02)
    assert s['e_z'] == pytest.approx(0.26, abs=0.02)


def test_rms_never_exceeds_max(thesis):
    for row in thesis.envelope.values():
        for cap in row.values():
            assert np.all(cap.rms_ug <= cap.max_ug + 1e-12)


# (plan kwargs, design kwargs) -> (max ±10°, max ±45°), docs/method.md §6.4 design scans.
SCANS = [
    ({'step_deg': 5.0}, {}, (1.77, 1.92)),
    ({'step_deg': 45.0}, {}, (2.06, 2.19)),
    ({'half_range_deg': 30.0}, {}, (1.89, 2.90)),
    ({}, {'sigma_phi_arcsec': 0.0}, (1.80, 2.00)),
    ({}, {'sigma_phi_arcsec': 1.0}, (2.57, 2.57)),
    ({}, {'priors': Priors(lambda_sigma_arcsec=0.25, delta_sigma_arcsec=0.25)}, (1.09, 1.51)),
    ({}, {'priors': Priors(lambda_sigma_arcsec=2.0, delta_sigma_arcsec=2.0)}, (6.90, 6.94)),
    ({}, {'averaging_s': 50.0, 'noise': NoiseModel()}, (1.94, 2.30)),
    ({}, {'averaging_s': 800.0, 'noise': NoiseModel()}, (1.80, 1.93)),
]


@pytest.mark.parametrize('plan_kw,design_kw,expected', SCANS,
                         ids=[f'{a}{b}' for a, b, _ in SCANS])
def test_reproduces_method_6_4_design_scans(plan_kw, design_kw, expected):
    acc = predict_plan_accuracy(Plan.build('thesis', **plan_kw), **design_kw)
    assert acc.envelope['all'][10.0].worst_ug == pytest.approx(expected[0], rel=0.03)
    assert acc.envelope['all'][45.0].worst_ug == pytest.approx(expected[1], rel=0.03)


def test_one_range_only_is_weak():
    positions = tuple(PlanPosition(face, math.radians(a)) for face in (1, 2)
                      for a in range(-45, 46, 15))
    acc = predict_plan_accuracy(Plan('upright only', positions))
    assert acc.envelope['all'][10.0].worst_ug == pytest.approx(61.0, rel=0.05)
    assert acc.envelope['all'][45.0].worst_ug == pytest.approx(68.0, rel=0.05)


def test_single_face_is_not_observable():
    phi = np.radians(np.r_[-45:46:15, 135:226:15])
    R = np.broadcast_to(np.eye(3), (phi.size, 3, 3))
    with pytest.raises(CovarianceError, match=r'not observable.*rank 1[0-9] of 24'):
        covariance_at(phi, 1, R, Parameters.zeros(), Stand(), Priors())


def test_noise_model_default_is_0_87_ug_at_200_s():
    # σ² = N²/T + B² with N = 10 μg·√s, B = 0.5 μg.
    assert NoiseModel().sigma(200.0) == pytest.approx(math.sqrt(10.0**2 / 200.0 + 0.5**2),
                                                      rel=1e-12)
    assert NoiseModel(sigma_ug=1.0).sigma(5.0) == 1.0


def test_noise_model_rejects_bad_averaging_time():
    with pytest.raises(CovarianceError, match='averaging_s must be > 0'):
        NoiseModel().sigma(0.0)


def test_priors_reject_negative_sigma():
    with pytest.raises(CovarianceError, match='delta_sigma_arcsec must be finite and >= 0'):
        Priors(delta_sigma_arcsec=-0.5)


def test_fixed_chi_needs_a_prior():
    with pytest.raises(CovarianceError, match='chi: no prior given'):
        Priors().sigmas(['chi'])


def test_fixed_chi_becomes_a_consider_quantity():
    acc = predict_plan_accuracy(Plan.build('thesis'), estimate_chi=False,
                                priors=Priors(chi_sigma_arcsec=1.0), sigma_phi_arcsec=0.0)
    assert 'chi' not in acc.covariance.names
    assert acc.covariance.consider_names[-1] == 'chi'
    cov = acc.covariance
    s = dict(zip(cov.names, cov.sensitivity[:, cov.consider_names.index('chi')]))
    # χ puts g c χ on X on both faces (docs/method.md §3.2): b_x absorbs it; b_y sees ∓g s χ, odd
    # across faces, which b_y cannot absorb (k_yx takes a share, the rest stays in residuals).
    # Central differences of 1″ leave 6e-12 relative on b_x.
    assert s['b_x'] == pytest.approx(-ARCSEC / UG * math.cos(math.pi / 4), rel=1e-10)
    assert abs(s['b_y']) < 1e-10


def test_delta_sensitivity_is_method_3_2(thesis):
    S = thesis.covariance.sensitivity[:, thesis.covariance.consider_names.index('Delta')]
    s = dict(zip(thesis.covariance.names, S))
    # δm_x = −c/(2s) δΔ, δm_y = +s/(2c) δΔ, δe_z = δΔ/2 at γ = 45°, ppm and arcsec per arcsec;
    # the central differences of 1″ leave 4e-10 relative, 2e-11 on the others.
    half = ARCSEC / UG / 2.0
    assert s['m_x'] == pytest.approx(-half, rel=4e-9)
    assert s['m_y'] == pytest.approx(+half, rel=4e-9)
    assert s['e_z'] == pytest.approx(0.5, rel=4e-9)
    others = [abs(v) for n, v in s.items() if n not in ('m_x', 'm_y', 'e_z')]
    assert max(others) < 2e-10


def test_lambda_moves_only_mounting_angles(thesis):
    # λ₁ tilts set-up 1 (e, and β against it); λ₂ tilts set-up 2 (β only), each by 1/√2.
    cov = thesis.covariance
    h = math.sqrt(0.5)
    for name, expected in (('lambda_1', {'e_x': -h, 'e_y': h, 'beta_x': h, 'beta_y': -h}),
                           ('lambda_2', {'e_x': 0.0, 'e_y': 0.0, 'beta_x': -h, 'beta_y': -h})):
        s = dict(zip(cov.names, cov.sensitivity[:, cov.consider_names.index(name)]))
        # Central differences of 1″ leave 5e-12.
        assert {n: s[n] for n in expected} == pytest.approx(expected, abs=5e-11), name
        intrinsic = [abs(s[n]) for n in PARAMETER_NAMES[:18]]
        assert max(intrinsic) < 5e-11


def test_g_moves_the_common_scale_factor(thesis):
    cov = thesis.covariance
    s = dict(zip(cov.names, cov.sensitivity[:, cov.consider_names.index('G')]))
    for n in ('m_x', 'm_y', 'm_z'):
        assert s[n] == pytest.approx(-1.0, abs=4e-9)   # central differences of 1 ppm: 4e-10


def test_jacobians_match_a_direct_perturbation():
    stand = Stand(delta=25 * 4.8481368e-6, lambdas=(1e-6, -2e-6), g_ratio=1.0012)
    params = Parameters.zeros()
    params.vector[INDEX['m_x']] = 1e-3
    phi = np.radians([-30.0, 10.0, 170.0])
    H = observation_jacobian(phi, 1, params, stand)
    from bacal_core.model import predict
    up, down = params.copy(), params.copy()
    up.vector[INDEX['e_z']] += ARCSEC
    down.vector[INDEX['e_z']] -= ARCSEC
    # Central difference of ±1″, μg per arcsec: its h² term is 2e-10 relative.
    direct = (predict(phi, 1, up, stand) - predict(phi, 1, down, stand)).ravel() / (2.0 * UG)
    np.testing.assert_allclose(H[:, INDEX['e_z']], direct, rtol=2e-9, atol=1e-12)
    Hc = consider_jacobian(phi, np.array([1, 1, 1]), params, stand, ['G'])
    # Z sees g cos φ to first order; the λ tilts of 1e-6 rad add 6e-7 relative.
    np.testing.assert_allclose(Hc[2::3, 0], np.cos(phi) * 1.0012, rtol=5e-6)


def test_table_text_lists_every_contribution(thesis):
    text = thesis.table()
    for label in SECTION_6_4:
        assert label in text


def test_time_symmetric_schedule_noise_only_is_method_6_4():
    acc = predict_plan_accuracy(Plan.build('time_symmetric'), sigma_phi_arcsec=0.0)
    noise = acc.envelope['noise only']
    assert noise[10.0].worst_ug == pytest.approx(0.37, abs=0.02)
    assert noise[45.0].worst_ug == pytest.approx(0.72, abs=0.02)


def test_drift_model_needs_the_time_symmetric_schedule():
    # docs/method.md §3.2: σ(drift) ≤ 0.23 μg/h time-symmetric; σ(d_y) = 4.8 μg/h monotonic.
    sym = predict_plan_accuracy(Plan.build('time_symmetric'), sigma_phi_arcsec=0.0, drift=True)
    mono = predict_plan_accuracy(Plan.build('thesis'), sigma_phi_arcsec=0.0, drift=True)
    assert sym.covariance.names[24:] == ['d_x', 'd_y', 'd_z']
    assert np.all(sym.covariance.sigma_noise[24:] < 0.235)
    assert mono.covariance.sigma_noise[25] == pytest.approx(4.8, rel=0.03)
    assert mono.envelope['noise only'][10.0].worst_ug > 5 * sym.envelope['noise only'][10.0] \
        .worst_ug


def test_unmodelled_drift_and_encoder_errors_are_method_6_4():
    acc = predict_plan_accuracy(Plan.build('thesis'), systematics=Systematics(
        drift_ug_per_h=1.0, encoder_arcsec=(0.4, 0.4)))
    drift = acc.systematic['drift 1/h']
    assert drift[10.0].worst_ug == pytest.approx(1.0, abs=0.1)
    enc1, enc2 = acc.systematic['enc 1phi 0.4"'], acc.systematic['enc 2phi 0.4"']
    assert 0.3 <= enc1[10.0].worst_ug <= 1.4 and 1.0 <= enc1[45.0].worst_ug <= 1.7
    assert 0.7 <= enc2[10.0].worst_ug <= 0.9 and 0.9 <= enc2[45.0].worst_ug <= 1.7
    assert 'drift 1/h' in acc.table()


def test_timing_places_the_faces_apart():
    t = Timing(settle_s=60.0, remount_s=600.0).mid_times(Plan.build('thesis'), 200.0)
    np.testing.assert_allclose(t[:2], [160.0, 420.0])
    assert t[14] - t[13] == pytest.approx(600.0 + 260.0)


# γ deg -> (max ±10° x/y/z, max ±45° x/y/z, σm_x, σm_y, σk_x, σk_y), docs/method.md §1.5 table.
GAMMA_TABLE = {
    15.0: ((1.9, 2.4, 1.2), (8.2, 2.5, 2.1), 4.9, 1.2, 15.1, 1.3),
    30.0: ((1.5, 2.2, 1.1), (2.8, 2.2, 2.0), 2.5, 1.3, 4.2, 1.6),
    35.26: ((1.6, 2.0, 1.1), (2.3, 2.0, 2.0), 2.1, 1.4, 3.3, 1.7),
    60.0: ((2.2, 1.4, 1.1), (2.2, 2.8, 2.0), 1.3, 2.5, 1.6, 4.2),
}


@pytest.mark.parametrize('gamma_deg', list(GAMMA_TABLE))
def test_reproduces_method_1_5_gamma_table(gamma_deg):
    cap10, cap45, mx, my, kx, ky = GAMMA_TABLE[gamma_deg]
    acc = predict_plan_accuracy(Plan.build('thesis'), stand=Stand(gamma=math.radians(gamma_deg)))
    np.testing.assert_allclose(acc.envelope['all'][10.0].max_ug, cap10, atol=0.06)
    np.testing.assert_allclose(acc.envelope['all'][45.0].max_ug, cap45, atol=0.11)
    s = dict(zip(acc.covariance.names, acc.covariance.sigma))
    np.testing.assert_allclose([s['m_x'], s['m_y'], s['k_x'], s['k_y']], [mx, my, kx, ky],
                               rtol=0.03, atol=0.06)


@pytest.mark.parametrize('gamma_deg, rank', [(0.0, 15), (90.0, 16)])
def test_gamma_0_and_90_are_unobservable(gamma_deg, rank):
    # docs/method.md §1.5: X or Y never sees gravity. At the nominal point the rank is 15 / 16
    # (the source quotes 16 / 17, presumably away from nominal, where second-order terms add one).
    with pytest.raises(CovarianceError, match=rf'not observable.*rank {rank} of 24'):
        predict_plan_accuracy(Plan.build('thesis'), stand=Stand(gamma=math.radians(gamma_deg)))
