"""Forward model (docs/method.md §1-§2) against the shared test vectors and its own algebra."""

import math

import numpy as np
import pytest

from bacal_core.geometry import exp_so3
from bacal_core.model import (coefficient_jacobian, coefficients_batch, generalized_coefficients,
                              harmonic_basis, harmonic_basis_derivative, Parameters, predict,
                              specific_force_block, Stand)
from bacal_core.parameters import PARAMETER_NAMES
from bacal_core.units import ARCSEC, G0, UG


def vector_stand(v):
    t = v['truth']
    return Stand.from_report(gamma_deg=v['gamma_deg'], delta_arcsec=t['Delta'],
                             level_arcsec=(t['lambda_1'], t['lambda_2']),
                             g_local_mps2=v['G_local_over_g0'] * G0)


def vector_truth(v):
    return Parameters.from_report({n: v['truth'][n] for n in PARAMETER_NAMES})


@pytest.mark.parametrize('face', [1, 2])
def test_generalized_coefficients_match_the_vectors(method_vectors, face):
    ref = method_vectors['faces'][f'face{face}']['generalized_coefficients_ug']
    c = generalized_coefficients(face, vector_truth(method_vectors), vector_stand(method_vectors))
    np.testing.assert_allclose(c / UG, np.array([ref['x'], ref['y'], ref['z']]), rtol=0,
                               atol=1e-6)


@pytest.mark.parametrize('face', [1, 2])
def test_outputs_match_the_vectors(method_vectors, face):
    phi = np.radians(method_vectors['table_angles_deg'])
    y = predict(phi, face, vector_truth(method_vectors), vector_stand(method_vectors))
    np.testing.assert_allclose(y / UG, method_vectors['faces'][f'face{face}']['y_ug'], rtol=0,
                               atol=1e-6)


def random_parameters(rng, misalignment_rad=0.5):
    scales = np.r_[[1e-3] * 3, [1e-3] * 3, [300 * ARCSEC] * 3, [3e-5] * 9, [1e-3] * 3,
                   [20 * ARCSEC] * 3]
    return Parameters(rng.normal(size=24) * scales,
                      exp_so3(rng.normal(size=3) * misalignment_rad))


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_exact_map_equals_direct_model_for_any_parameters(seed):
    """Eq. (2.2) reproduces eqs. (1.1)+(2.1) exactly, also with a large R_n and lambda != 0."""
    rng = np.random.default_rng(seed)
    stand = Stand(gamma=math.radians(40.0), delta=30 * ARCSEC,
                  lambdas=(0.8 * ARCSEC, -0.6 * ARCSEC), g_ratio=1.0013)
    p = random_parameters(rng)
    phi = rng.uniform(-math.pi, math.pi, 50)
    for face in (1, 2):
        c = generalized_coefficients(face, p, stand)
        np.testing.assert_allclose(harmonic_basis(phi) @ c.T, predict(phi, face, p, stand),
                                   rtol=0, atol=1e-15)


def test_nominal_specific_force_of_section_1_4():
    stand = Stand()
    phi = np.radians([-45.0, 0.0, 30.0, 180.0])
    s = np.sin(phi) / math.sqrt(2)
    f1 = specific_force_block(phi, 1, stand, np.eye(3), np.zeros(3), np.zeros(2), 0.0)
    f2 = specific_force_block(phi, 2, stand, np.eye(3), np.zeros(3), np.zeros(2), 0.0)
    np.testing.assert_allclose(f1, np.c_[s, s, np.cos(phi)], atol=1e-15)
    np.testing.assert_allclose(f2, np.c_[-s, s, np.cos(phi)], atol=1e-15)


def test_first_order_table_entries():
    """Spot checks of section 2.3 (first order; products like chi Delta stay below 5e-9 g)."""
    stand = Stand(delta=25 * ARCSEC)
    v = np.zeros(24)
    v[PARAMETER_NAMES.index('m_z')] = 2e-6
    v[PARAMETER_NAMES.index('chi')] = 8 * ARCSEC
    v[PARAMETER_NAMES.index('e_z')] = 5 * ARCSEC
    v[PARAMETER_NAMES.index('k_xz')] = 3e-6
    p = Parameters(v)
    s = c = math.sqrt(0.5)
    c1 = generalized_coefficients(1, p, stand)
    c2 = generalized_coefficients(2, p, stand)
    assert c1[2, 2] == pytest.approx(1 + 2e-6, abs=5e-9)
    assert c1[0, 0] == pytest.approx(c * 8 * ARCSEC, abs=5e-9)
    assert c1[1, 0] == pytest.approx(-s * 8 * ARCSEC, abs=5e-9)
    assert c2[1, 0] == pytest.approx(+s * 8 * ARCSEC, abs=5e-9)
    assert c1[0, 3] == pytest.approx(0.5 * s * 3e-6, abs=5e-9)
    assert c2[0, 3] == pytest.approx(-0.5 * s * 3e-6, abs=5e-9)
    assert c2[0, 1] == pytest.approx(-s + c * (5 - 25) * ARCSEC, abs=5e-9)


def test_jacobian_matches_a_wide_difference():
    rng = np.random.default_rng(7)
    p = random_parameters(rng)
    stand = Stand(delta=20 * ARCSEC)
    J = coefficient_jacobian(2, p, stand)
    assert J.shape == (15, 24)
    h = 1e-5
    wide = np.array([(coefficients_batch((p.vector + h * d)[None], p.R_n, 2, stand)
                      - coefficients_batch((p.vector - h * d)[None], p.R_n, 2, stand))[0]
                     .ravel() / (2 * h) for d in np.eye(24)]).T
    np.testing.assert_allclose(J, wide, rtol=0, atol=1e-8)


def test_basis_and_its_derivative():
    phi = np.array([0.3, -1.2])
    F = harmonic_basis(phi)
    np.testing.assert_allclose(F[:, 3], np.sin(2 * phi))
    assert harmonic_basis(phi, degree=3).shape == (2, 7)
    h = 1e-6
    np.testing.assert_allclose(harmonic_basis_derivative(phi),
                               (harmonic_basis(phi + h) - harmonic_basis(phi - h)) / (2 * h),
                               atol=1e-9)
    with pytest.raises(ValueError, match='degree must be a positive integer'):
        harmonic_basis(phi, degree=0)
    with pytest.raises(ValueError, match='phi must be finite'):
        harmonic_basis([0.0, math.nan])


def test_parameters_report_round_trip_and_validation(method_vectors):
    p = vector_truth(method_vectors)
    report = p.report()
    for n in PARAMETER_NAMES:
        assert report[n] == pytest.approx(method_vectors['truth'][n], rel=1e-12)
    assert p.get('b_x') == pytest.approx(250e-6)
    assert p.chi == pytest.approx(8 * ARCSEC)
    np.testing.assert_allclose(p.beta, np.array([15, -10]) * ARCSEC)
    missing = dict(method_vectors['truth'])
    del missing['k_zy']
    del missing['chi']
    with pytest.raises(ValueError, match='missing parameters: k_zy, chi'):
        Parameters.from_report(missing)
    with pytest.raises(ValueError, match='unknown parameters: Delta'):
        Parameters.from_report(method_vectors['truth'])
    with pytest.raises(ValueError, match=r'vector must have shape \(24,\)'):
        Parameters(np.zeros(23))
    with pytest.raises(ValueError, match='non-finite: m_y'):
        Parameters(np.where(np.arange(24) == 4, np.nan, 0.0))
    with pytest.raises(ValueError, match='R_n must be a rotation matrix'):
        Parameters.zeros(R_n=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(KeyError, match="'k_q'"):
        p.get('k_q')


def test_stand_from_report_and_validation():
    s = Stand.from_report(gamma_deg=45.0, delta_arcsec=25.0, level_arcsec=(0.5, -0.25),
                          g_local_mps2=9.8192, chi_arcsec=3.0)
    assert s.gamma == pytest.approx(math.pi / 4)
    assert s.psi(2) == pytest.approx(-(math.pi / 4 + 25 * ARCSEC))
    assert s.level(2) == pytest.approx(-0.25 * ARCSEC)
    assert s.g_ratio == pytest.approx(9.8192 / 9.80665)
    assert s.chi_known == pytest.approx(3 * ARCSEC)
    with pytest.raises(ValueError, match=r'gamma must be in \[0, pi/2\]'):
        Stand(gamma=-0.1)
    with pytest.raises(ValueError, match='g_ratio'):
        Stand(g_ratio=9.81)
    with pytest.raises(ValueError, match='delta_arcsec must be finite'):
        Stand.from_report(gamma_deg=45.0, delta_arcsec=math.nan, level_arcsec=(0, 0),
                          g_local_mps2=9.81)
    with pytest.raises(ValueError, match='level_arcsec must be'):
        Stand.from_report(gamma_deg=45.0, delta_arcsec=0.0, level_arcsec=(0.0,),
                          g_local_mps2=9.81)
    with pytest.raises(ValueError, match=r'face must be one of \(1, 2\), got 3'):
        s.psi(3)
