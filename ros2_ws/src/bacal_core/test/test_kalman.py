"""Step (a): filterpy's Joseph-form KF in ug against the information form (docs/method.md §4.4)."""

import numpy as np
import pytest

from bacal_core.method.kalman import (face_design, filterpy_fit, fit, information_fit, KalmanError,
                                      PRIOR_VARIANCE_UG2)
from bacal_core.units import ARCSEC


def plan(step_deg=15.0):
    lo = np.arange(-45.0, 45.0 + 1e-9, step_deg)
    return np.radians(np.r_[lo, lo + 180.0])


def noisy_problem(seed, phi, drift=False):
    rng = np.random.default_rng(seed)
    t = np.arange(phi.size) * 260.0 if drift else None
    H = face_design(phi, t)
    truth = rng.normal(size=H.shape[2]) * 50.0
    dy = rng.normal(size=(phi.size, 3)) * 7e5
    R = np.eye(3) + (0.2 * ARCSEC) ** 2 * np.einsum('ka,kb->kab', dy, dy)
    z = np.einsum('kab,b->ka', H, truth) + np.einsum(
        'kab,kb->ka', np.linalg.cholesky(R), rng.normal(size=(phi.size, 3)))
    return H, z, R, truth


def test_face_design_structure():
    phi = np.array([0.1, 0.5])
    H = face_design(phi)
    assert H.shape == (2, 3, 15)
    np.testing.assert_array_equal(H[:, 0, 5:], 0.0)
    np.testing.assert_allclose(H[1, 2, 10:15], [1, np.sin(0.5), np.cos(0.5), np.sin(1.0),
                                                np.cos(1.0)])
    Hd = face_design(phi, t=[0.0, 7200.0])
    assert Hd.shape == (2, 3, 18)
    np.testing.assert_allclose(Hd[:, 1, 16], [-1.0, 1.0])


@pytest.mark.parametrize('seed, drift, step',
                         [(0, False, 15.0), (1, True, 15.0), (2, False, 5.0)])
def test_filterpy_joseph_equals_information_form(seed, drift, step):
    """With the same prior the sequential filter in ug reproduces the batch solution."""
    H, z, R, _ = noisy_problem(seed, plan(step), drift)
    kf = filterpy_fit(H, z, R, prior_variance=PRIOR_VARIANCE_UG2)
    info = information_fit(H, z, R, prior_variance=PRIOR_VARIANCE_UG2)
    scale = np.max(np.abs(info.x))
    np.testing.assert_allclose(kf.x, info.x, rtol=0, atol=1e-7 * scale)
    np.testing.assert_allclose(kf.P, info.P, rtol=0, atol=1e-5 * np.max(np.abs(info.P)))
    assert np.min(np.linalg.eigvalsh(kf.P)) > 0


@pytest.mark.parametrize('seed', [5, 6])
def test_diffuse_and_finite_prior_agree_on_iteration_residuals(seed):
    """On ug-sized residuals (as in the iteration) the 1e8 ug^2 prior costs < 1e-7 ug."""
    H, z, R, _ = noisy_problem(seed, plan())
    z = z / 50.0
    np.testing.assert_allclose(filterpy_fit(H, z, R).x, information_fit(H, z, R).x, rtol=0,
                               atol=1e-7)


def test_information_fit_is_unbiased_with_honest_covariance():
    nees = []
    for seed in range(200):
        H, z, R, truth = noisy_problem(seed, plan())
        res = information_fit(H, z, R)
        err = res.x - truth
        nees.append(err @ res.information @ err)
    # mean of chi^2(15) over 200 runs: 15 +- 3 sigma of sqrt(2*15/200)
    assert abs(np.mean(nees) - 15.0) < 3 * np.sqrt(30.0 / 200)


def test_fit_dispatch_and_errors():
    H, z, R, _ = noisy_problem(3, plan())
    np.testing.assert_allclose(fit(H, z, R, 'information').x, information_fit(H, z, R).x)
    with pytest.raises(KalmanError, match="method must be one of .* got 'qr'"):
        fit(H, z, R, 'qr')
    with pytest.raises(KalmanError, match=r'z must have shape \(14, 3\)'):
        information_fit(H, z[:3], R)
    bad = z.copy()
    bad[4, 1] = np.nan
    with pytest.raises(KalmanError, match=r'z is not finite at measurements \[4\]'):
        filterpy_fit(H, bad, R)


@pytest.mark.parametrize('solve', [information_fit, filterpy_fit])
@pytest.mark.parametrize('variance', [0.0, -1.0, float('nan'), float('inf')])
def test_prior_variance_must_be_positive_and_finite(solve, variance):
    H, z, R, _ = noisy_problem(3, plan())
    with pytest.raises(KalmanError, match=rf'prior_variance must be positive, got {variance!r}'):
        solve(H, z, R, prior_variance=variance)


def test_too_few_angles_make_the_face_singular():
    phi = np.radians([-45.0, 0.0, 45.0, 180.0])
    H, z, R, _ = noisy_problem(4, phi)
    with pytest.raises(KalmanError, match='face design is singular: information matrix'):
        information_fit(H, z, R)
    with pytest.raises(KalmanError, match='face design is singular'):
        filterpy_fit(H, z, R)
