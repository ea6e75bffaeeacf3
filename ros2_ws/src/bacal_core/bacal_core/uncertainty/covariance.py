"""Covariance of the calibration (docs/method.md §6.1-§6.2): noise-only and consider terms.

Everything here works in reporting units (μg, ppm, arcsec, μg/g²) for the parameters and in μg
for the block outputs, so that matrices are well scaled:

- `observation_jacobian` — H = ∂y/∂p per dwell and channel (§6.1);
- `NoiseModel`, `noise_covariances` — σ_a²(T) = N²/T + B² of an averaged output and
  R_k = σ_a² I + σ_φ² ∂_φy ∂_φyᵀ (§4.4, §6.1);
- `consider_covariance` — P = P_n + S P_c Sᵀ for the known-but-uncertain stand quantities
  λ₁, λ₂, Δ, G (and χ when it is fixed), §6.2; `covariance_at` does the same for a plan.

The working envelope (§6.3) is `bacal_core.uncertainty.envelope`, the plan design tool (§6.4)
`bacal_core.uncertainty.design`.
"""

from dataclasses import dataclass, field, replace
import math
from typing import Mapping, Sequence

import numpy as np
import numpy.typing as npt

from bacal_core.method.solver import Estimate
from bacal_core.model import (coefficient_jacobian, generalized_coefficients, harmonic_basis,
                              harmonic_basis_derivative, Parameters, Stand)
from bacal_core.parameters import INDEX, PARAMETER_NAMES, REPORT_SCALE
from bacal_core.run.dwell import RunData
from bacal_core.units import ARCSEC, PPM, UG

Array = npt.NDArray[np.float64]

#: Consider (known-but-uncertain) stand quantities, reporting units arcsec, arcsec, arcsec, ppm,
#: arcsec.
CONSIDER_NAMES: tuple[str, ...] = ('lambda_1', 'lambda_2', 'Delta', 'G', 'chi')
CONSIDER_UNITS: dict[str, str] = {'lambda_1': 'arcsec', 'lambda_2': 'arcsec',
                                  'Delta': 'arcsec', 'G': 'ppm', 'chi': 'arcsec'}


class CovarianceError(ValueError):
    """A covariance cannot be formed (unobservable plan, bad prior, shape mismatch)."""


def check_nonnegative(name: str, value: float | None,
                      allow_none: bool = False) -> float | None:
    """Return ``value`` as a float if it is finite and >= 0 (or None if allowed), else raise."""
    if value is None:
        if allow_none:
            return None
        raise CovarianceError(f'{name} must be a number, got None')
    v = float(value)
    if not math.isfinite(v) or v < 0:
        raise CovarianceError(f'{name} must be finite and >= 0, got {value!r}')
    return v


@dataclass(frozen=True)
class Priors:
    """1σ priors of the known stand quantities (docs/method.md §6.2), reporting units.

    Attributes
    ----------
    lambda_sigma_arcsec : float
        Level readings λ₁, λ₂ (each, independent), arcsec.
    delta_sigma_arcsec : float
        Attested inter-face angle Δ, arcsec.
    g_sigma_ppm : float
        Local gravity G, ppm.
    chi_sigma_arcsec : float or None
        Attested axis elevation χ, arcsec; used only when χ is fixed (not estimated).
    """

    lambda_sigma_arcsec: float = 0.5
    delta_sigma_arcsec: float = 0.5
    g_sigma_ppm: float = 1.0
    chi_sigma_arcsec: float | None = None

    def __post_init__(self) -> None:
        check_nonnegative('lambda_sigma_arcsec', self.lambda_sigma_arcsec)
        check_nonnegative('delta_sigma_arcsec', self.delta_sigma_arcsec)
        check_nonnegative('g_sigma_ppm', self.g_sigma_ppm)
        check_nonnegative('chi_sigma_arcsec', self.chi_sigma_arcsec, allow_none=True)

    def sigmas(self, names: Sequence[str]) -> Array:
        """Return the prior 1σ of the consider quantities ``names`` (reporting units)."""
        table = {'lambda_1': self.lambda_sigma_arcsec, 'lambda_2': self.lambda_sigma_arcsec,
                 'Delta': self.delta_sigma_arcsec, 'G': self.g_sigma_ppm,
                 'chi': self.chi_sigma_arcsec}
        out = []
        for name in names:
            if name not in table:
                raise CovarianceError(f'unknown consider quantity {name!r}; '
                                      f'known: {CONSIDER_NAMES}')
            value = table[name]
            if value is None:
                raise CovarianceError(f'{name}: no prior given (chi_sigma_arcsec is None)')
            out.append(value)
        return np.array(out, dtype=float)


# ------------------------------------------------------------------------------ Jacobians


def _faces_of(face: npt.ArrayLike, n: int) -> Array:
    f = np.asarray(face)
    if f.ndim == 0:
        f = np.full(n, int(f))
    if f.shape != (n,):
        raise CovarianceError(f'face must be a scalar or shape ({n},), got {f.shape}')
    return f.astype(int)


def observation_jacobian(phi: npt.ArrayLike, face: npt.ArrayLike, params: Parameters,
                         stand: Stand, names: Sequence[str] = PARAMETER_NAMES) -> Array:
    """Return H = ∂y/∂p of the averaged outputs (docs/method.md §6.1).

    Parameters
    ----------
    phi : (N,) array_like
        Table readings, rad.
    face : int or (N,) array_like
        Face of each reading.
    params : Parameters
        Linearization point.
    stand : Stand
    names : sequence of str
        Columns, a subset of ``PARAMETER_NAMES`` (e.g. without ``chi`` when χ is fixed).

    Returns
    -------
    H : (3 N, len(names)) ndarray
        Rows dwell-major (x, y, z of dwell 0, then dwell 1, ...), μg per reporting unit.
    """
    p = np.atleast_1d(np.asarray(phi, dtype=float))
    faces = _faces_of(face, p.size)
    cols = [INDEX[n] for n in names]
    scale = np.array([REPORT_SCALE[n] for n in names]) / UG
    H = np.zeros((p.size, 3, len(names)))
    for j in np.unique(faces):
        sel = faces == j
        J = coefficient_jacobian(int(j), params, stand).reshape(3, 5, -1)[:, :, cols]
        H[sel] = np.einsum('nh,chp->ncp', harmonic_basis(p[sel]), J)
    return (H * scale).reshape(3 * p.size, len(names))


def _coefficients_ug(face: int, params: Parameters, stand: Stand) -> Array:
    return generalized_coefficients(face, params, stand) / UG


def consider_jacobian(phi: npt.ArrayLike, face: npt.ArrayLike, params: Parameters,
                      stand: Stand, names: Sequence[str]) -> Array:
    """Return H_c = ∂y/∂c for the consider quantities ``names`` (see `CONSIDER_NAMES`).

    Central differences of the exact model with steps of 1 reporting unit (arcsec, ppm); the
    model is linear in them to 1e-10 relative at that step.

    Returns
    -------
    Hc : (3 N, len(names)) ndarray
        μg per arcsec (λ₁, λ₂, Δ, χ) or per ppm (G).
    """
    p = np.atleast_1d(np.asarray(phi, dtype=float))
    faces = _faces_of(face, p.size)
    Hc = np.zeros((p.size, 3, len(names)))
    for col, name in enumerate(names):
        sides = []
        for h in (+1.0, -1.0):
            st, pr = stand, params
            if name == 'chi':
                pr = params.copy()
                pr.vector[INDEX['chi']] += h * ARCSEC
            else:
                st = _stand_perturbed(stand, name, h)
            y = np.zeros((p.size, 3))
            for j in np.unique(faces):
                sel = faces == j
                y[sel] = harmonic_basis(p[sel]) @ _coefficients_ug(int(j), pr, st).T
            sides.append(y)
        Hc[:, :, col] = (sides[0] - sides[1]) / 2.0
    return Hc.reshape(3 * p.size, len(names))


def output_slope(phi: npt.ArrayLike, face: npt.ArrayLike, params: Parameters,
                 stand: Stand) -> Array:
    """Return ∂y/∂φ at each reading, (N, 3), μg per rad (exact, from the harmonic form)."""
    p = np.atleast_1d(np.asarray(phi, dtype=float))
    faces = _faces_of(face, p.size)
    d = np.zeros((p.size, 3))
    for j in np.unique(faces):
        sel = faces == j
        d[sel] = harmonic_basis_derivative(p[sel]) @ _coefficients_ug(int(j), params, stand).T
    return d


def noise_covariances(cov_ug2: Array, slope_ug_per_rad: Array,
                      sigma_phi_arcsec: float) -> Array:
    """Return R_k = cov_k + σ_φ² ∂_φy ∂_φyᵀ per dwell, (N, 3, 3), μg² (docs/method.md §4.4).

    Parameters
    ----------
    cov_ug2 : (N, 3, 3) array_like
        Covariance of each averaged output, μg².
    slope_ug_per_rad : (N, 3) array_like
        ∂y/∂φ, μg/rad.
    sigma_phi_arcsec : float
        Table-angle noise 1σ, arcsec.
    """
    s = check_nonnegative('sigma_phi_arcsec', sigma_phi_arcsec)
    assert s is not None
    d = np.asarray(slope_ug_per_rad, dtype=float)
    return np.asarray(cov_ug2, dtype=float) + (s * ARCSEC) ** 2 * np.einsum('ni,nj->nij', d, d)


def information(H: Array, R: Array) -> tuple[Array, Array]:
    """Return the Fisher information Σ Hₖᵀ Rₖ⁻¹ Hₖ and the weighted Hᵀ W (for consider terms).

    Parameters
    ----------
    H : (3 N, n) ndarray
    R : (N, 3, 3) ndarray
        Per-dwell noise covariance, same output units as H.

    Returns
    -------
    info : (n, n) ndarray
    HtW : (n, 3 N) ndarray
    """
    N = R.shape[0]
    if H.shape[0] != 3 * N:
        raise CovarianceError(f'H has {H.shape[0]} rows, R describes {N} dwells (3 rows each)')
    W = np.linalg.inv(R)
    Hk = H.reshape(N, 3, -1)
    HtW = np.einsum('nci,ncd->ind', Hk, W).reshape(H.shape[1], 3 * N)
    return HtW @ H, HtW


def invert_information(info: Array, names: Sequence[str]) -> Array:
    """Return info⁻¹, or raise CovarianceError naming the unobservable direction."""
    w, V = np.linalg.eigh(0.5 * (info + info.T))
    if w[0] <= w[-1] * 1e-13:
        v = V[:, 0]
        top = np.argsort(-np.abs(v))[:4]
        combo = ', '.join(f'{v[i]:+.3f} {names[i]}' for i in top)
        raise CovarianceError(f'not observable: the information matrix is singular '
                              f'(rank {int(np.sum(w > w[-1] * 1e-13))} of {len(names)}); '
                              f'null direction ≈ {combo}')
    return (V / w) @ V.T


@dataclass
class ConsiderCovariance:
    """Noise-only and total covariance of the estimate (docs/method.md §6.2), reporting units.

    Attributes
    ----------
    names : list of str
        Estimated parameters (rows/columns).
    noise : (n, n) ndarray
        P_n = (Σ Hᵀ R⁻¹ H)⁻¹.
    sensitivity : (n, n_c) ndarray
        S = ∂p̂/∂ĉ = −P_n Σ Hᵀ R⁻¹ H_c: shift of the estimate per unit error of the value the
        estimator is told (told minus true) of each consider quantity.
    consider_names : list of str
    consider_sigma : (n_c,) ndarray
    total : (n, n) ndarray
        P = P_n + S P_c Sᵀ.
    """

    names: list[str]
    noise: Array
    sensitivity: Array
    consider_names: list[str]
    consider_sigma: Array
    total: Array = field(init=False)

    def __post_init__(self) -> None:
        Pc = np.diag(self.consider_sigma ** 2)
        self.total = self.noise + self.sensitivity @ Pc @ self.sensitivity.T
        self.total = 0.5 * (self.total + self.total.T)

    @property
    def sigma(self) -> Array:
        """Return the total 1σ, (n,)."""
        return np.sqrt(np.diag(self.total))

    @property
    def sigma_noise(self) -> Array:
        """Return the noise-only 1σ, (n,)."""
        return np.sqrt(np.diag(self.noise))

    def contribution(self, consider: Sequence[str] = ()) -> Array:
        """Return P_n plus the consider terms of ``consider`` only, (n, n)."""
        idx = [self.consider_names.index(c) for c in consider]
        S = self.sensitivity[:, idx]
        return self.noise + S @ np.diag(self.consider_sigma[idx] ** 2) @ S.T


def covariance_at(phi: npt.ArrayLike, face: npt.ArrayLike, R_ug2: Array, params: Parameters,
                  stand: Stand, priors: Priors, names: Sequence[str] = PARAMETER_NAMES,
                  extra: Mapping[str, Array] | None = None) -> ConsiderCovariance:
    """Return the consider covariance for readings ``phi`` on ``face`` with noise ``R_ug2``.

    Parameters
    ----------
    phi : (N,) array_like
        Table readings, rad.
    face : int or (N,) array_like
    R_ug2 : (N, 3, 3) ndarray
        Noise covariance of each averaged output incl. the table-angle term, μg².
    params : Parameters
        Linearization point (the estimate, or nominal for design).
    stand : Stand
    priors : Priors
    names : sequence of str
        Estimated parameters; ``chi`` missing means χ is fixed and becomes a consider
        quantity (if ``priors.chi_sigma_arcsec`` is given).
    extra : mapping name -> (3 N,) ndarray, optional
        Further estimated unknowns (e.g. drift d_x, d_y, d_z) and their Jacobian columns, μg
        per reporting unit; appended after ``names``.
    """
    H = observation_jacobian(phi, face, params, stand, names)
    names = list(names)
    if extra:
        H = np.concatenate([H, np.stack(list(extra.values()), axis=1)], axis=1)
        names += list(extra)
    consider = ['lambda_1', 'lambda_2', 'Delta', 'G']
    if 'chi' not in names and priors.chi_sigma_arcsec is not None:
        consider.append('chi')
    Hc = consider_jacobian(phi, face, params, stand, consider)
    info, HtW = information(H, R_ug2)
    Pn = invert_information(info, names)
    S = -Pn @ HtW @ Hc
    return ConsiderCovariance(names, Pn, S, consider, priors.sigmas(consider))


def _stand_perturbed(stand: Stand, name: str, h: float) -> Stand:
    if name in ('lambda_1', 'lambda_2'):
        lam = list(stand.lambdas)
        lam[int(name[-1]) - 1] += h * ARCSEC
        return replace(stand, lambdas=tuple(lam))
    if name == 'Delta':
        return replace(stand, delta=stand.delta + h * ARCSEC)
    if name == 'G':
        return replace(stand, g_ratio=stand.g_ratio * (1.0 + h * PPM))
    raise CovarianceError(f'{name} is not a stand quantity; known: lambda_1, lambda_2, Delta, G')


def consider_covariance(run: RunData, estimate: Estimate, priors: Priors,
                        noise: Array | None = None) -> ConsiderCovariance:
    """Return the noise-only and total covariance of an estimate of ``run`` (docs/method.md §6.2).

    Uses the estimate's own Jacobian (``jacobian``, μg per reporting unit, with any drift or
    bias-jump extensions), its noise weights R_k⁻¹ and its ``free`` mask; the consider
    Jacobians are central differences of ``estimate.predict_ug`` in λ₁, λ₂, Δ (±1″) and G
    (±1 ppm). When χ is held fixed, its column of the Jacobian makes χ a consider quantity.

    Parameters
    ----------
    run : RunData
    estimate : solver.Estimate
    priors : Priors
    noise : (n, n) ndarray, optional
        Noise-only covariance of the free parameters when the dwells are not independent
        (`method.noise.dwell_correlation`); default (Σ Hᵀ R⁻¹ H)⁻¹.

    Returns
    -------
    ConsiderCovariance
        Over the estimated (free) parameters, in ``estimate.names`` order.

    Raises
    ------
    CovarianceError
        χ is held fixed but ``priors.chi_sigma_arcsec`` is None, or shapes disagree.
    """
    names = list(estimate.names)
    free = np.asarray(estimate.free, dtype=bool)
    J = np.asarray(estimate.jacobian, dtype=float)
    W = np.asarray(estimate.noise_weights, dtype=float)
    n_dwell = len(run.dwells)
    if J.shape != (3 * n_dwell, len(names)) or W.shape != (n_dwell, 3, 3):
        raise CovarianceError(f'estimate does not match the run: jacobian {J.shape}, '
                              f'noise_weights {W.shape}, {n_dwell} dwells, {len(names)} names')
    consider = ['lambda_1', 'lambda_2', 'Delta', 'G']
    columns = []
    for name in consider:
        plus = estimate.predict_ug(run, _stand_perturbed(run.stand, name, +1.0))
        minus = estimate.predict_ug(run, _stand_perturbed(run.stand, name, -1.0))
        columns.append(((plus - minus) / 2.0).ravel())
    held = [n for n, f in zip(names, free) if not f]
    for name in held:
        if name != 'chi':
            raise CovarianceError(f'held parameter {name!r} has no prior; only chi can be held')
        if priors.chi_sigma_arcsec is None:
            raise CovarianceError('chi is held fixed (chi_mode fixed): give '
                                  'priors.chi_sigma_arcsec, the attested chi uncertainty')
        consider.append('chi')
        columns.append(J[:, names.index('chi')])
    Hc = np.stack(columns, axis=1)
    free_names = [n for n, f in zip(names, free) if f]
    H = J[:, free]
    Hk = H.reshape(n_dwell, 3, -1)
    HtW = np.einsum('nci,ncd->ind', Hk, W).reshape(H.shape[1], 3 * n_dwell)
    Pn = invert_information(HtW @ H, free_names)
    S = -Pn @ HtW @ Hc
    if noise is not None:
        if noise.shape != Pn.shape:
            raise CovarianceError(f'noise covariance {noise.shape} for {len(free_names)} free '
                                  'parameters')
        Pn = noise
    return ConsiderCovariance(free_names, Pn, S, consider, priors.sigmas(consider))


@dataclass(frozen=True)
class NoiseModel:
    """Per-dwell noise of an averaged output (docs/method.md §6.1): σ²(T) = N²/T + B².

    Attributes
    ----------
    density_ug_rt_s : float
        White-noise density N, μg·√s.
    floor_ug : float
        Flicker floor B, μg.
    sigma_ug : float or None
        If given, σ of an average regardless of T, μg (as in docs/method.md §6.4's baseline, 1 μg).
    """

    density_ug_rt_s: float = 10.0
    floor_ug: float = 0.5
    sigma_ug: float | None = None

    def __post_init__(self) -> None:
        check_nonnegative('density_ug_rt_s', self.density_ug_rt_s)
        check_nonnegative('floor_ug', self.floor_ug)
        check_nonnegative('sigma_ug', self.sigma_ug, allow_none=True)

    def sigma(self, averaging_s: float) -> float:
        """Return σ of one averaged output over ``averaging_s`` seconds, μg."""
        if self.sigma_ug is not None:
            return self.sigma_ug
        if not (math.isfinite(averaging_s) and averaging_s > 0):
            raise CovarianceError(f'averaging_s must be > 0, got {averaging_s!r}')
        return math.sqrt(self.density_ug_rt_s ** 2 / averaging_s + self.floor_ug ** 2)
