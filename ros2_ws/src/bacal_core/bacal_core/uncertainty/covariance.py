"""Covariance of the calibration: noise-only, consider terms, working envelope, plan design.

METHOD.md §6. Everything here works in reporting units (μg, ppm, arcsec, μg/g²) for the
parameters and in μg for the block outputs, so that matrices are well scaled:

- `observation_jacobian` — H = ∂y/∂p per dwell and channel (§6.1);
- `noise_weights` — R_k⁻¹ with R_k = cov(ȳ_k) + σ_φ² ∂_φy ∂_φyᵀ (§4.4, §6.1);
- `consider_covariance` — P = P_n + S P_c Sᵀ for the known-but-uncertain stand quantities
  λ₁, λ₂, Δ, G (and χ when it is fixed), §6.2;
- `working_envelope_error` — 1σ stand-frame specific-force error over tilt caps, §6.3;
- `predict_plan_accuracy` — the design tool: accuracy of a plan before it is run, §6.4.
"""

from dataclasses import dataclass, field, replace
import math
from typing import Mapping, Sequence, TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from bacal_core.compensation import Compensator
from bacal_core.model import (block_output, coefficient_jacobian, generalized_coefficients,
                              harmonic_basis, harmonic_basis_derivative, Parameters, Stand)
from bacal_core.run.plan import Plan
from bacal_core.units import ARCSEC, G0, INDEX, PARAMETER_NAMES, PPM, REPORT_SCALE, UG

if TYPE_CHECKING:
    from bacal_core.method.solver import Estimate
    from bacal_core.run.dwell import RunData

Array = npt.NDArray[np.float64]

#: One μg in m/s².
UG_MPS2 = UG * G0
#: Consider (known-but-uncertain) stand quantities, reporting units arcsec, arcsec, arcsec, ppm,
#: arcsec.
CONSIDER_NAMES: tuple[str, ...] = ('lambda_1', 'lambda_2', 'Delta', 'G', 'chi')
CONSIDER_UNITS: dict[str, str] = {'lambda_1': 'arcsec', 'lambda_2': 'arcsec',
                                  'Delta': 'arcsec', 'G': 'ppm', 'chi': 'arcsec'}
#: Tilt caps of METHOD.md §6.3, deg.
DEFAULT_CAPS_DEG: tuple[float, ...] = (10.0, 45.0)
#: Parameters that change the compensated specific force (intrinsic + mounting e).
COMPENSATION_NAMES: tuple[str, ...] = PARAMETER_NAMES[:21]


class CovarianceError(ValueError):
    """A covariance cannot be formed (unobservable plan, bad prior, shape mismatch)."""


def _nonneg(name: str, value: float | None, allow_none: bool = False) -> float | None:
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
    """1σ priors of the known stand quantities (METHOD.md §6.2), reporting units.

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
        _nonneg('lambda_sigma_arcsec', self.lambda_sigma_arcsec)
        _nonneg('delta_sigma_arcsec', self.delta_sigma_arcsec)
        _nonneg('g_sigma_ppm', self.g_sigma_ppm)
        _nonneg('chi_sigma_arcsec', self.chi_sigma_arcsec, allow_none=True)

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
    """Return H = ∂y/∂p of the averaged outputs (METHOD.md §6.1).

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
    """Return R_k = cov_k + σ_φ² ∂_φy ∂_φyᵀ per dwell, (N, 3, 3), μg² (METHOD.md §4.4).

    Parameters
    ----------
    cov_ug2 : (N, 3, 3) array_like
        Covariance of each averaged output, μg².
    slope_ug_per_rad : (N, 3) array_like
        ∂y/∂φ, μg/rad.
    sigma_phi_arcsec : float
        Table-angle noise 1σ, arcsec.
    """
    s = _nonneg('sigma_phi_arcsec', sigma_phi_arcsec)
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
    """Noise-only and total covariance of the estimate (METHOD.md §6.2), reporting units.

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


def consider_covariance(run: 'RunData', estimate: 'Estimate',
                        priors: Priors) -> ConsiderCovariance:
    """Return the noise-only and total covariance of an estimate of ``run`` (METHOD.md §6.2).

    Uses the estimate's own Jacobian (``jacobian``, μg per reporting unit, with any drift or
    bias-jump extensions), its noise weights R_k⁻¹ and its ``free`` mask; the consider
    Jacobians are central differences of ``estimate.predict_ug`` in λ₁, λ₂, Δ (±1″) and G
    (±1 ppm). When χ is held fixed, its column of the Jacobian makes χ a consider quantity.

    Parameters
    ----------
    run : RunData
    estimate : solver.Estimate
    priors : Priors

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
    return ConsiderCovariance(free_names, Pn, S, consider, priors.sigmas(consider))


# ------------------------------------------------------------------------ working envelope


def cap_directions(cap_deg: float, n_rings: int = 12, n_azimuth: int = 48) -> tuple[Array,
                                                                                    Array]:
    """Return unit 'up' directions over a tilt cap and their solid-angle weights.

    Equal-area cells (uniform in cos tilt and azimuth) for the RMS, plus the level attitude and
    the cap edge so that the maximum is taken where it usually is.

    Returns
    -------
    up : (M, 3) ndarray
        Unit vectors in the stand frame (z up at level).
    weight : (M,) ndarray
        Solid-angle weights of the equal-area cells (0 for the extra level/edge points), sum 1.
    """
    if not (math.isfinite(cap_deg) and 0.0 < cap_deg <= 90.0):
        raise CovarianceError(f'cap_deg must be in (0, 90], got {cap_deg!r}')
    cmin = math.cos(math.radians(cap_deg))
    cz = 1.0 - (np.arange(n_rings) + 0.5) / n_rings * (1.0 - cmin)
    az = (np.arange(n_azimuth) + 0.5) / n_azimuth * 2.0 * math.pi
    tilt = np.concatenate([np.arccos(cz), [0.0, math.radians(cap_deg)]])
    weight_ring = np.concatenate([np.full(n_rings, 1.0 / n_rings), [0.0, 0.0]])
    t, a = np.meshgrid(tilt, az, indexing='ij')
    up = np.stack([np.sin(t) * np.cos(a), np.sin(t) * np.sin(a), np.cos(t)], axis=-1)
    w = np.repeat(weight_ring / n_azimuth, n_azimuth)
    return up.reshape(-1, 3), w


def envelope_jacobian(f_stand: Array, params: Parameters,
                      names: Sequence[str] = PARAMETER_NAMES) -> Array:
    """Return G = ∂f̂^O/∂p̂ of the compensated stand-frame force (METHOD.md §6.3).

    A synthetic output is made from the true ``params`` at stand-frame forces ``f_stand``
    and compensated (`compensation.Compensator`) with parameters perturbed by ±1 reporting unit.

    Parameters
    ----------
    f_stand : (M, 3) ndarray
        Stand-frame specific force, g0 units.
    params : Parameters
        Truth / linearization point; its ``C_stand_block`` is the block alignment.
    names : sequence of str
        Columns; parameters without effect on the compensation (β, χ) give zero columns.

    Returns
    -------
    G : (M, 3, len(names)) ndarray
        μg per reporting unit.
    """
    C = params.C_stand_block
    y = block_output(f_stand @ C, params) * G0
    G = np.zeros((f_stand.shape[0], 3, len(names)))
    for col, name in enumerate(names):
        if name not in COMPENSATION_NAMES:
            continue
        sides = []
        for h in (+1.0, -1.0):
            pr = params.copy()
            pr.vector[INDEX[name]] += h * REPORT_SCALE[name]
            sides.append(Compensator(pr, pr.C_stand_block).stand_frame(y))
        G[:, :, col] = (sides[0] - sides[1]) / (2.0 * UG_MPS2)
    return G


@dataclass
class EnvelopeAccuracy:
    """1σ calibration-induced stand-frame specific-force error over one tilt cap.

    Attributes
    ----------
    cap_deg : float
    max_ug, rms_ug : (3,) ndarray
        Per axis x, y, z: maximum and solid-angle RMS over the cap, μg.
    """

    cap_deg: float
    max_ug: Array
    rms_ug: Array

    @property
    def max_arcsec(self) -> Array:
        """Return ``max_ug`` as arcsec-equivalent tilt (1″·g₀ = 4.848 μg), (3,)."""
        return self.max_ug / (ARCSEC / UG)

    @property
    def worst_ug(self) -> float:
        """Return the maximum over the three axes, μg."""
        return float(np.max(self.max_ug))

    def as_dict(self) -> dict:
        """Return plain numbers for a calibration file or report."""
        return {'max_ug': [float(v) for v in self.max_ug],
                'rms_ug': [float(v) for v in self.rms_ug],
                'max_arcsec': [float(v) for v in self.max_arcsec]}


def working_envelope_errors(covariances: Mapping[str, Array], params: Parameters,
                            names: Sequence[str] = PARAMETER_NAMES,
                            caps_deg: Sequence[float] = DEFAULT_CAPS_DEG,
                            g_ratio: float = 1.0) -> dict[str, dict[float, EnvelopeAccuracy]]:
    """Map several parameter covariances to the working envelope (METHOD.md §6.3).

    The envelope Jacobians are formed once per cap and shared by all covariances.

    Parameters
    ----------
    covariances : mapping label -> (n, n) array_like
        Parameter covariances in reporting units, rows ``names``.
    params : Parameters
        Linearization point (the estimate).
    names : sequence of str
    caps_deg : sequence of float
        Tilt caps (all tilt azimuths), deg.
    g_ratio : float
        |f| = g_loc / g0 at the attitudes.

    Returns
    -------
    dict label -> dict cap_deg -> EnvelopeAccuracy
    """
    Ps = {}
    for label, cov in covariances.items():
        P = np.asarray(cov, dtype=float)
        if P.shape != (len(names), len(names)):
            raise CovarianceError(f'covariance {label!r} has shape {P.shape}, names give '
                                  f'{len(names)}')
        Ps[label] = P
    out: dict[str, dict[float, EnvelopeAccuracy]] = {label: {} for label in Ps}
    for cap in caps_deg:
        up, w = cap_directions(float(cap))
        G = envelope_jacobian(up * g_ratio, params, names)
        for label, P in Ps.items():
            var = np.einsum('mai,ij,maj->ma', G, P, G)
            sig = np.sqrt(np.maximum(var, 0.0))
            out[label][float(cap)] = EnvelopeAccuracy(float(cap), sig.max(axis=0),
                                                      np.sqrt(w @ (sig ** 2)))
    return out


def working_envelope_error(covariance: Array, params: Parameters,
                           names: Sequence[str] = PARAMETER_NAMES,
                           caps_deg: Sequence[float] = DEFAULT_CAPS_DEG,
                           g_ratio: float = 1.0) -> dict[float, EnvelopeAccuracy]:
    """Map one parameter covariance to the working envelope (see `working_envelope_errors`)."""
    return working_envelope_errors({'covariance': covariance}, params, names, caps_deg,
                                   g_ratio)['covariance']


# ------------------------------------------------------------------------------ design tool


@dataclass(frozen=True)
class Timing:
    """When the dwells of a plan happen (for drift): settle, average, re-mount between faces.

    Attributes
    ----------
    settle_s : float
        Still time before each average, s.
    remount_s : float
        Time between the last dwell of face 1 and the first of face 2, s.
    """

    settle_s: float = 60.0
    remount_s: float = 600.0

    def __post_init__(self) -> None:
        _nonneg('settle_s', self.settle_s)
        _nonneg('remount_s', self.remount_s)

    def mid_times(self, plan: Plan, averaging_s: float) -> Array:
        """Return the mid-time of each dwell in plan order, s (first face starts at 0)."""
        t, out, last_face = 0.0, [], None
        for pos in plan.positions:
            if last_face is not None and pos.face != last_face:
                t += self.remount_s
            t += self.settle_s
            out.append(t + averaging_s / 2.0)
            t += averaging_s
            last_face = pos.face
        return np.array(out)


def drift_columns(t_mid: Array) -> dict[str, Array]:
    """Return the Jacobian columns of the drift d_x, d_y, d_z (μg per μg/h), (3 N,) each.

    The reference time is the mean dwell mid-time, as in the estimator.
    """
    dt_h = (t_mid - np.mean(t_mid)) / 3600.0
    out = {}
    for ch, name in enumerate(('d_x', 'd_y', 'd_z')):
        col = np.zeros((t_mid.size, 3))
        col[:, ch] = dt_h
        out[name] = col.ravel()
    return out


@dataclass(frozen=True)
class Systematics:
    """Deterministic errors of a plan (METHOD.md §6.2, §6.4), reported as envelope biases.

    Attributes
    ----------
    drift_ug_per_h : float
        Unmodelled linear drift, the same on every channel, μg/h.
    encoder_arcsec : tuple of float
        Amplitudes of the table-encoder periodic error at 1φ and 2φ, arcsec; the worst of
        phases 0°, 15°, ..., 345° is reported.
    """

    drift_ug_per_h: float = 0.0
    encoder_arcsec: tuple[float, float] = (0.0, 0.0)

    @property
    def active(self) -> bool:
        """Return whether any systematic term is non-zero."""
        return self.drift_ug_per_h != 0.0 or any(a != 0.0 for a in self.encoder_arcsec)

    def output_errors(self, phi: Array, t_mid: Array,
                      slope_ug_per_rad: Array) -> dict[str, list[Array]]:
        """Return label -> output errors δy (N, 3) μg of each term (encoder: one per phase)."""
        out = {}
        if self.drift_ug_per_h:
            dt_h = (t_mid - t_mid[0]) / 3600.0
            out[f'drift {self.drift_ug_per_h:g}/h'] = [np.outer(dt_h, np.ones(3))
                                                       * self.drift_ug_per_h]
        for order, amp in enumerate(self.encoder_arcsec, start=1):
            if amp:
                out[f'enc {order}phi {amp:g}"'] = [
                    slope_ug_per_rad * (amp * ARCSEC * np.sin(order * phi + math.radians(deg))
                                        )[:, None] for deg in range(0, 360, 15)]
        return out


def bias_envelope(dp: Array, params: Parameters, names: Sequence[str],
                  caps_deg: Sequence[float], g_ratio: float) -> dict[float, EnvelopeAccuracy]:
    """Return the max and RMS over each cap of |G δp|, a deterministic parameter error."""
    out = {}
    for cap in caps_deg:
        up, w = cap_directions(float(cap))
        err = np.abs(envelope_jacobian(up * g_ratio, params, names) @ dp)
        out[float(cap)] = EnvelopeAccuracy(float(cap), err.max(axis=0), np.sqrt(w @ err ** 2))
    return out


@dataclass(frozen=True)
class NoiseModel:
    """Per-dwell noise of an averaged output (METHOD.md §6.1): σ²(T) = N²/T + B².

    Attributes
    ----------
    density_ug_rt_s : float
        White-noise density N, μg·√s.
    floor_ug : float
        Flicker floor B, μg.
    sigma_ug : float or None
        If given, σ of an average regardless of T, μg (as in METHOD.md §6.4's baseline, 1 μg).
    """

    density_ug_rt_s: float = 10.0
    floor_ug: float = 0.5
    sigma_ug: float | None = None

    def __post_init__(self) -> None:
        _nonneg('density_ug_rt_s', self.density_ug_rt_s)
        _nonneg('floor_ug', self.floor_ug)
        _nonneg('sigma_ug', self.sigma_ug, allow_none=True)

    def sigma(self, averaging_s: float) -> float:
        """Return σ of one averaged output over ``averaging_s`` seconds, μg."""
        if self.sigma_ug is not None:
            return self.sigma_ug
        if not (math.isfinite(averaging_s) and averaging_s > 0):
            raise CovarianceError(f'averaging_s must be > 0, got {averaging_s!r}')
        return math.sqrt(self.density_ug_rt_s ** 2 / averaging_s + self.floor_ug ** 2)


#: Rows of the design table: label -> consider quantities included.
CONTRIBUTIONS: dict[str, tuple[str, ...]] = {
    'noise only': (),
    '+ lambda': ('lambda_1', 'lambda_2'),
    '+ Delta': ('Delta',),
    '+ G': ('G',),
    'all': ('lambda_1', 'lambda_2', 'Delta', 'G'),
}


@dataclass
class PlanAccuracy:
    """Predicted accuracy of a plan (the design tool's answer).

    Attributes
    ----------
    plan : Plan
    averaging_s : float
    sigma_a_ug : float
        σ of one averaged output, μg.
    sigma_phi_arcsec : float
    covariance : ConsiderCovariance
        Noise-only and total, reporting units.
    envelope : dict label -> dict cap_deg -> EnvelopeAccuracy
        Per row of `CONTRIBUTIONS`.
    systematic : dict label -> dict cap_deg -> EnvelopeAccuracy
        Deterministic envelope errors of each systematic term (max and RMS of |error|, not
        1σ; encoder terms: the worst phase per axis), when `Systematics` were given.
    """

    plan: Plan
    averaging_s: float
    sigma_a_ug: float
    sigma_phi_arcsec: float
    covariance: ConsiderCovariance
    envelope: dict[str, dict[float, EnvelopeAccuracy]]
    systematic: dict[str, dict[float, EnvelopeAccuracy]] = field(default_factory=dict)

    @property
    def n_positions(self) -> int:
        """Return the number of averaged positions over both faces."""
        return len(self.plan.positions)

    def table(self) -> str:
        """Return the envelope table as aligned text (μg, per axis x / y / z)."""
        caps = sorted(next(iter(self.envelope.values())))
        head = f'{"contribution":<14}' + ''.join(
            f' | max ±{c:g}° x / y / z   | rms ±{c:g}° x / y / z  ' for c in caps)
        lines = [head, '-' * len(head)]
        for label, row in {**self.envelope, **self.systematic}.items():
            cells = ''.join(
                f' | {_xyz(row[c].max_ug)} | {_xyz(row[c].rms_ug)}' for c in caps)
            lines.append(f'{label:<14}{cells}')
        return '\n'.join(lines)


def _xyz(v: Array) -> str:
    return ' / '.join(f'{x:5.2f}' for x in v).ljust(21)


def predict_plan_accuracy(plan: Plan, averaging_s: float = 200.0,
                          noise: NoiseModel = NoiseModel(sigma_ug=1.0),
                          sigma_phi_arcsec: float = 0.2, priors: Priors = Priors(),
                          stand: Stand | None = None, params: Parameters | None = None,
                          caps_deg: Sequence[float] = DEFAULT_CAPS_DEG,
                          estimate_chi: bool = True, drift: bool = False,
                          timing: Timing = Timing(),
                          systematics: Systematics = Systematics()) -> PlanAccuracy:
    """Predict the calibration accuracy of a plan before running it (METHOD.md §6.3-§6.4).

    Parameters
    ----------
    plan : Plan
        Positions (face, φ) to average.
    averaging_s : float
        Averaging time per position, s.
    noise : NoiseModel
        Noise of one averaged output; default σ = 1 μg (the §6.4 baseline).
    sigma_phi_arcsec : float
        Table-angle noise 1σ, arcsec.
    priors : Priors
        Knowledge of λ, Δ, G (and χ when ``estimate_chi`` is False).
    stand : Stand, optional
        Default γ = 45°, Δ = λ = 0, G = 1.
    params : Parameters, optional
        Linearization point; default nominal (all zero, R_n = I).
    caps_deg : sequence of float
        Tilt caps for the envelope, deg.
    estimate_chi : bool
        False: χ is known (a consider quantity with ``priors.chi_sigma_arcsec``).
    drift : bool
        Estimate a per-channel linear drift continuous over both faces (METHOD.md §4.1).
    timing : Timing
        Settling and re-mounting times that place the dwells in time (drift only).
    systematics : Systematics
        Deterministic errors whose effect on the envelope is reported separately.

    Returns
    -------
    PlanAccuracy

    Raises
    ------
    CovarianceError
        The plan cannot determine the parameters (names the null direction).
    """
    stand = Stand() if stand is None else stand
    params = Parameters.zeros() if params is None else params
    sigma_a = noise.sigma(averaging_s)
    phi = np.array([p.phi for p in plan.positions])
    face = np.array([p.face for p in plan.positions])
    slope = output_slope(phi, face, params, stand)
    R = noise_covariances(np.broadcast_to(np.eye(3) * sigma_a ** 2, (phi.size, 3, 3)), slope,
                          sigma_phi_arcsec)
    base = list(PARAMETER_NAMES if estimate_chi else PARAMETER_NAMES[:-1])
    t_mid = timing.mid_times(plan, averaging_s)
    extra = drift_columns(t_mid) if drift else None
    cov = covariance_at(phi, face, R, params, stand, priors, base, extra)
    covs = {label: cov.contribution(consider) for label, consider in CONTRIBUTIONS.items()}
    covs['all'] = cov.total
    envelope = working_envelope_errors(covs, params, cov.names, caps_deg, stand.g_ratio)
    bias = {}
    if systematics.active:
        H = np.concatenate([observation_jacobian(phi, face, params, stand, base)]
                           + ([np.stack(list(extra.values()), axis=1)] if extra else []), axis=1)
        info, HtW = information(H, R)
        P = invert_information(info, cov.names)
        for label, errors in systematics.output_errors(phi, t_mid, slope).items():
            per_phase = [bias_envelope(P @ HtW @ dy.ravel(), params, cov.names, caps_deg,
                                       stand.g_ratio) for dy in errors]
            bias[label] = {cap: EnvelopeAccuracy(cap,
                                                 np.max([b[cap].max_ug for b in per_phase], 0),
                                                 np.max([b[cap].rms_ug for b in per_phase], 0))
                           for cap in per_phase[0]}
    return PlanAccuracy(plan, float(averaging_s), sigma_a, float(sigma_phi_arcsec), cov,
                        envelope, bias)
