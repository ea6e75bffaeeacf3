"""
Step (a) of the two-step method (docs/method.md §4.4): per-face generalized coefficients.

The state of one face is the correction to its generalized coefficients, channel-major
(x: 1, sin phi, cos phi, sin 2phi, cos 2phi; then y; then z; 15 states for degree 2), optionally
followed by one linear drift slope per channel (x, y, z; 18 states). The measurements are the
residuals z_k = y_k - h(phi_k) of the dwells of that face. Everything here is in scaled units:
micro-g for accelerations, micro-g/h for drift slopes, hours for time, which keeps a sequential
filter well conditioned (section 4.4 warns against g units).
"""

from dataclasses import dataclass
from typing import Optional

from filterpy.kalman import KalmanFilter
import numpy as np
import numpy.typing as npt

from bacal_core.model import harmonic_basis
from bacal_core.units import HOUR

Array = npt.NDArray[np.float64]

#: Diffuse prior variance of the sequential filter, ug^2 (section 4.4: P0 ~ 1e8 ug^2).
PRIOR_VARIANCE_UG2 = 1e8
KALMAN_METHODS = ('filterpy', 'information')


class KalmanError(ValueError):
    """Step (a) cannot be solved (singular face design or bad measurement inputs)."""


@dataclass
class CoefficientFit:
    """
    Result of step (a) for one face.

    Attributes
    ----------
    x : (n,) ndarray
        Coefficient corrections, ug (drift slopes ug/h).
    P : (n, n) ndarray
        Their covariance.
    information : (n, n) ndarray
        Inverse of P: the weight of step (b).

    """

    x: Array
    P: Array
    information: Array


def face_design(phi: npt.ArrayLike, t: Optional[npt.ArrayLike] = None,
                t_ref: Optional[float] = None, degree: int = 2) -> Array:
    """
    Return the measurement matrices H_k = blockdiag(F(phi_k), F(phi_k), F(phi_k)) [| drift].

    Parameters
    ----------
    phi : (N,) array_like
        Table readings, rad.
    t : (N,) array_like, optional
        Dwell mid-times, s. When given, three drift columns (t_k - t_ref) in hours follow.
    t_ref : float, optional
        Reference time of the drift columns, s; default the mean of ``t``.
    degree : int
        Highest harmonic of the basis.

    Returns
    -------
    H : (N, 3, 3 (1 + 2 degree) [+ 3]) ndarray

    """
    F = harmonic_basis(phi, degree)
    n, nb = F.shape
    drift = t is not None
    H = np.zeros((n, 3, 3 * nb + (3 if drift else 0)))
    for ch in range(3):
        H[:, ch, ch * nb:(ch + 1) * nb] = F
    if t is not None:
        tt = np.asarray(t, dtype=float)
        if tt.shape != (n,) or not np.all(np.isfinite(tt)):
            raise KalmanError(f't must be {n} finite times, got {tt.tolist()}')
        ref = float(np.mean(tt)) if t_ref is None else float(t_ref)
        for ch in range(3):
            H[:, ch, 3 * nb + ch] = (tt - ref) / HOUR
    return H


def _check(H: Array, z: Array, R: Array) -> tuple[Array, Array, Array]:
    H, z, R = (np.asarray(a, dtype=float) for a in (H, z, R))
    if H.ndim != 3 or H.shape[1] != 3:
        raise KalmanError(f'H must have shape (N, 3, n), got {H.shape}')
    n = H.shape[0]
    if z.shape != (n, 3):
        raise KalmanError(f'z must have shape ({n}, 3), got {z.shape}')
    if R.shape != (n, 3, 3):
        raise KalmanError(f'R must have shape ({n}, 3, 3), got {R.shape}')
    for name, a in (('H', H), ('z', z), ('R', R)):
        if not np.all(np.isfinite(a)):
            bad = np.unique(np.argwhere(~np.isfinite(a))[:, 0]).tolist()
            raise KalmanError(f'{name} is not finite at measurements {bad}')
    return H, z, R


def _check_prior_variance(prior_variance: float) -> float:
    if not (np.isfinite(prior_variance) and prior_variance > 0):
        raise KalmanError(f'prior_variance must be positive, got {prior_variance!r}')
    return prior_variance


def information_fit(H: npt.ArrayLike, z: npt.ArrayLike, R: npt.ArrayLike,
                    prior_variance: Optional[float] = None) -> CoefficientFit:
    """
    Solve step (a) in information form: Lambda = sum H^T R^-1 H, x = Lambda^-1 sum H^T R^-1 z.

    Parameters
    ----------
    H : (N, 3, n) array_like
        Measurement matrices.
    z : (N, 3) array_like
        Residuals, ug.
    R : (N, 3, 3) array_like
        Measurement noise covariances, ug^2.
    prior_variance : float, optional
        Variance of a zero-mean prior, ug^2, as in `filterpy_fit`; None for a diffuse prior.

    Returns
    -------
    CoefficientFit

    """
    Ha, za, Ra = _check(np.asarray(H), np.asarray(z), np.asarray(R))
    W = np.linalg.inv(Ra)
    info = np.einsum('kai,kab,kbj->ij', Ha, W, Ha)
    if prior_variance is not None:
        info = info + np.eye(info.shape[0]) / _check_prior_variance(prior_variance)
    xi = np.einsum('kai,kab,kb->i', Ha, W, za)
    info = 0.5 * (info + info.T)
    try:
        L = np.linalg.cholesky(info)
    except np.linalg.LinAlgError:
        raise KalmanError(f'face design is singular: information matrix of {info.shape[0]} '
                          f'states from {Ha.shape[0]} measurements is not positive definite') \
            from None
    Linv = np.linalg.inv(L)
    P = Linv.T @ Linv
    return CoefficientFit(P @ xi, P, info)


def filterpy_fit(H: npt.ArrayLike, z: npt.ArrayLike, R: npt.ArrayLike,
                 prior_variance: float = PRIOR_VARIANCE_UG2) -> CoefficientFit:
    """
    Solve step (a) with filterpy's sequential `KalmanFilter` (Joseph-form update).

    The state is constant (F = I, Q = 0); one update per dwell, in the order given, from the
    prior x = 0, P = prior_variance * I.

    Parameters
    ----------
    H : (N, 3, n) array_like
        Measurement matrices.
    z : (N, 3) array_like
        Residuals, ug.
    R : (N, 3, 3) array_like
        Measurement noise covariances, ug^2.
    prior_variance : float
        Diffuse prior variance, ug^2.

    Returns
    -------
    CoefficientFit

    """
    Ha, za, Ra = _check(np.asarray(H), np.asarray(z), np.asarray(R))
    _check_prior_variance(prior_variance)
    n = Ha.shape[2]
    kf = KalmanFilter(dim_x=n, dim_z=3)
    kf.x = np.zeros((n, 1))
    kf.P = np.eye(n) * prior_variance
    for Hk, zk, Rk in zip(Ha, za, Ra):
        kf.update(zk[:, None], R=Rk, H=Hk)
    P = 0.5 * (kf.P + kf.P.T)
    try:
        info = np.linalg.inv(P)
    except np.linalg.LinAlgError:
        raise KalmanError('face design is singular: the filter covariance is singular') \
            from None
    info = 0.5 * (info + info.T)
    if np.min(np.linalg.eigvalsh(info)) <= 100.0 / prior_variance:
        raise KalmanError(f'face design is singular: {n} states are not all observed by '
                          f'{Ha.shape[0]} measurements (some stay at the prior)')
    return CoefficientFit(kf.x[:, 0].copy(), P, info)


def fit(H: npt.ArrayLike, z: npt.ArrayLike, R: npt.ArrayLike,
        method: str = 'filterpy') -> CoefficientFit:
    """Solve step (a) with ``method`` ('filterpy' or 'information'); see those functions."""
    if method == 'filterpy':
        return filterpy_fit(H, z, R)
    if method == 'information':
        return information_fit(H, z, R)
    raise KalmanError(f'method must be one of {KALMAN_METHODS}, got {method!r}')
