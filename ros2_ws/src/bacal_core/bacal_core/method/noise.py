"""The dwell noise of one run (docs/method.md §6.1): σ²(T) = N²/T + B², both from the run itself.

The run logic gives each dwell the covariance of its mean that the scatter of its accelerometer
windows shows (`bacal_core.run.logic`): white noise only, with n − 1 degrees of freedom, about
20-30 % relative error on a variance at ten windows and still 10 % at two hundred. Weighting
dwells by those noisy values costs efficiency, and the scatter within a dwell cannot see the
flicker floor B, which moves the whole dwell mean. `estimate_noise` therefore

- pools the white part over every dwell of the run: the per-window covariance
  Σ_w = Σ_k (n_k − 1) n_k C_k / Σ_k (n_k − 1) (n_k windows, C_k the dwell's covariance of the
  mean), so that dwell k gets Σ_w / n_k (windows of one run have one length);
- estimates one floor B for the three channels from the dwell-to-dwell scatter: per face, the
  generalized-coefficient fit of §4.4 (5 harmonics per channel, plus a drift column per channel
  when drift is estimated) weighted by R_k(B²) = Σ_w/n_k + σ_φ² ∂_φy ∂_φyᵀ + B² I leaves
  χ²(B²) with Σ_j (3 n_j − p_j) degrees of freedom; B² is the root of χ²(B²) = dof, 0 when the
  white prediction already explains the scatter (χ²(0) ≤ dof). It is bounded above by the data:
  no B beyond what makes the residual scatter exactly as large as predicted. The fit is linear
  and independent of the 24 parameters, so the estimator later sees fixed weights;
- or takes B from the stand file (``noise_floor_ug``), the explicit override.

`NoiseEstimate.apply` returns the run with each dwell's covariance Σ_w/n_k + B² I; the
estimator adds the table-angle term itself (`problem.RunModel.noise`).

Flicker slower than a dwell also correlates the means of neighbouring dwells, which the weights
above treat as independent: the errors of the estimate are then larger than (Σ Hᵀ R⁻¹ H)⁻¹
says. `dwell_correlation` measures that correlation from the residuals of the final estimate
and gives the covariance of the estimate under it (docs/method.md §6.1).
"""

from dataclasses import dataclass, replace
import math
from typing import Any, Optional

import numpy as np
import numpy.typing as npt
from scipy.optimize import brentq
from scipy.special import chdtri

from bacal_core.method.kalman import face_design
from bacal_core.method.solver import Estimate
from bacal_core.model import harmonic_basis_derivative
from bacal_core.run.dwell import RunData
from bacal_core.units import ARCSEC, G0, UG

Array = npt.NDArray[np.float64]

#: Harmonic degree of the per-face fit (that of the exact model, §2.2).
DEGREE = 2
#: Where the estimated floor comes from (`NoiseEstimate.source`).
ESTIMATED, STAND_FILE = 'estimated from the run', 'stand file (noise_floor_ug)'


class NoiseEstimateError(ValueError):
    """The dwell noise cannot be estimated (no dwells, bad inputs); the message says why."""


@dataclass(frozen=True)
class NoiseEstimate:
    """The run's dwell noise model.

    Attributes
    ----------
    window_cov_ug2 : (3, 3) ndarray
        Pooled covariance of one accelerometer window mean, μg².
    window_dof : int
        Degrees of freedom it is pooled from, Σ (n_k − 1).
    floor_ug : float
        Flicker floor B, μg (one for the three channels).
    source : str
        `ESTIMATED` or `STAND_FILE`.
    floor_dof : int
        Residual degrees of freedom of the per-face fits that B was estimated from (0 when it
        was given).
    chi2_white : float or None
        χ² of those fits with B = 0 (None when B was given); above ``floor_dof`` it is what
        the floor explains.
    """

    window_cov_ug2: Array
    window_dof: int
    floor_ug: float
    source: str
    floor_dof: int = 0
    chi2_white: Optional[float] = None

    def dwell_cov_ug2(self, n_windows: int) -> Array:
        """Return the covariance of a dwell mean over ``n_windows`` windows, μg², (3, 3)."""
        return self.window_cov_ug2 / n_windows + self.floor_ug ** 2 * np.eye(3)

    def white_density_ug_rt_s(self, window_s: float) -> Array:
        """Return the white-noise density N per channel for windows of ``window_s`` s, μg·√s."""
        return np.sqrt(np.diag(self.window_cov_ug2) * window_s)

    def apply(self, run: RunData) -> RunData:
        """Return ``run`` with every dwell's covariance from this model (y, φ, times kept)."""
        scale = (G0 * UG) ** 2
        dwells = [replace(d, cov=self.dwell_cov_ug2(d.n_samples) * scale) for d in run.dwells]
        return RunData(dwells=dwells, stand=run.stand, metadata=dict(run.metadata))


def pooled_window_covariance(run: RunData) -> tuple[Array, int]:
    """Return the pooled per-window covariance (3, 3) [μg²] and its degrees of freedom."""
    total = np.zeros((3, 3))
    dof = 0
    for d in run.dwells:
        if d.n_samples < 2:
            continue
        w = d.n_samples - 1
        total += w * d.n_samples * d.cov / (G0 * UG) ** 2
        dof += w
    if dof == 0:
        raise NoiseEstimateError('no dwell averages 2 or more windows: the white noise of the '
                                 'run cannot be estimated')
    return total / dof, dof


class _FaceFits:
    """The per-face generalized-coefficient fits of §4.4 as a function of B²."""

    def __init__(self, run: RunData, window_cov: Array, sigma_phi: float, drift: bool) -> None:
        self.faces = []
        self.dof = 0
        for j in sorted({d.face for d in run.dwells}):
            dw = [d for d in run.dwells if d.face == j]
            phi = np.array([d.phi for d in dw])
            t = np.array([d.t_mid for d in dw]) if drift else None
            H = face_design(phi, t, None, DEGREE)
            p = H.shape[2]
            if 3 * len(dw) <= p:
                continue
            y = np.array([d.y for d in dw]) / (G0 * UG)
            white = window_cov[None, :, :] / np.array([d.n_samples for d in dw])[:, None, None]
            fit = self._solve(H, y, white)
            if fit is None:
                continue
            dF = harmonic_basis_derivative(phi, DEGREE)
            nb = 2 * DEGREE + 1
            slope = np.stack([dF @ fit[0][c * nb:(c + 1) * nb] for c in range(3)], axis=1)
            base = white + sigma_phi ** 2 * np.einsum('ka,kb->kab', slope, slope)
            self.faces.append((H, y, base))
            self.dof += 3 * len(dw) - p

    @staticmethod
    def _solve(H: Array, y: Array, R: Array) -> Optional[tuple[Array, float]]:
        W = np.linalg.inv(R)
        A = np.einsum('kai,kab,kbj->ij', H, W, H)
        g = np.einsum('kai,kab,kb->i', H, W, y)
        try:
            L = np.linalg.cholesky(0.5 * (A + A.T))
        except np.linalg.LinAlgError:
            return None
        c = np.linalg.solve(L.T, np.linalg.solve(L, g))
        r = y - np.einsum('kai,i->ka', H, c)
        return c, float(np.einsum('ka,kab,kb->', r, W, r))

    def chi2(self, b2: float) -> float:
        total = 0.0
        for H, y, base in self.faces:
            fit = self._solve(H, y, base + b2 * np.eye(3))
            if fit is None:
                raise NoiseEstimateError('a face design became singular while fitting the '
                                         'flicker floor')
            total += fit[1]
        return total


def estimate_noise(run: RunData, sigma_phi_arcsec: float, drift: bool = False,
                   floor_ug: Optional[float] = None) -> NoiseEstimate:
    """Return the dwell noise model of ``run`` (see the module text).

    Parameters
    ----------
    run : RunData
        Dwells with the white covariance of their means (``cov``, m²/s⁴) and window counts.
    sigma_phi_arcsec : float
        Table-angle noise 1σ the estimator assumes, arcsec.
    drift : bool
        Whether the estimator fits a linear drift (then each face's fit has a drift column per
        channel).
    floor_ug : float, optional
        The flicker floor B from the stand file, μg; None estimates it from the run.

    Returns
    -------
    NoiseEstimate

    Raises
    ------
    NoiseEstimateError
        No dwell with 2 or more windows, or a negative or non-finite ``floor_ug`` or
        ``sigma_phi_arcsec``.
    """
    if not (math.isfinite(sigma_phi_arcsec) and sigma_phi_arcsec >= 0):
        raise NoiseEstimateError(f'sigma_phi_arcsec must be finite and >= 0, got '
                                 f'{sigma_phi_arcsec!r}')
    window_cov, dof = pooled_window_covariance(run)
    if floor_ug is not None:
        if not (math.isfinite(floor_ug) and floor_ug >= 0):
            raise NoiseEstimateError(f'noise_floor_ug must be finite and >= 0, got '
                                     f'{floor_ug!r}')
        return NoiseEstimate(window_cov, dof, float(floor_ug), STAND_FILE)
    fits = _FaceFits(run, window_cov, sigma_phi_arcsec * ARCSEC, drift)
    if fits.dof == 0:
        return NoiseEstimate(window_cov, dof, 0.0, ESTIMATED, 0, None)
    chi2_white = fits.chi2(0.0)
    if chi2_white <= fits.dof:
        return NoiseEstimate(window_cov, dof, 0.0, ESTIMATED, fits.dof, chi2_white)
    hi = float(np.max(np.diag(window_cov)))
    while fits.chi2(hi) > fits.dof:
        hi *= 4.0
    b2 = brentq(lambda v: fits.chi2(v) - fits.dof, 0.0, hi, xtol=1e-6 * hi, rtol=1e-10)
    return NoiseEstimate(window_cov, dof, math.sqrt(b2), ESTIMATED, fits.dof, chi2_white)


def weigh(run: RunData, sigma_phi_arcsec: float, drift: bool = False,
          floor_ug: Optional[float] = None) -> tuple[RunData, dict[str, Any]]:
    """Return ``run`` weighted by its noise model and the provenance entries that state it.

    The entries are ``noise_floor_ug`` (B, μg), ``noise_floor_source`` (`ESTIMATED` or
    `STAND_FILE`), ``noise_floor_dof`` and ``white_noise_ug_rt_s`` (N per channel, μg·√s,
    for the mean window length of the run). A run without dwells is returned as it is (the
    estimator names what is missing).
    """
    if not run.dwells:
        return run, {}
    noise = estimate_noise(run, sigma_phi_arcsec, drift, floor_ug)
    window_s = float(np.median([(d.t_end - d.t_start) / d.n_samples for d in run.dwells]))
    return noise.apply(run), {
        'noise_floor_ug': round(noise.floor_ug, 4), 'noise_floor_source': noise.source,
        'noise_floor_dof': noise.floor_dof,
        'white_noise_ug_rt_s': [round(float(v), 4)
                                for v in noise.white_density_ug_rt_s(window_s)]}


#: Neighbour lags (in dwells of one face, in time order) whose covariance `dwell_correlation`
#: estimates.
CORRELATION_LAGS = 2
#: Confidence level of the test that the residuals show dependence between dwells.
CORRELATION_LEVEL = 0.95


@dataclass(frozen=True)
class DwellCorrelation:
    """The dwell-to-dwell covariance of a run's outputs, measured from an estimate's residuals.

    The model: Cov(y_k, y_l) = s R_k for k = l and c_m I for dwells m apart on one face (in time
    order), zero across faces; R_k is the covariance the estimator weighted dwell k with. It is
    used only when the residuals reject independence (s = 1, c = 0) at `CORRELATION_LEVEL`.

    Attributes
    ----------
    applied : bool
        Whether the test rejected independence (else ``covariance`` is (Hᵀ W H)⁻¹).
    wald : float
        The test statistic: the Wald χ² of (ŝ − 1, ĉ_1 ... ĉ_L) under independence.
    threshold : float
        Its quantile at `CORRELATION_LEVEL` (χ² with L + 1 degrees of freedom).
    scale : float
        s, >= 1 (the weights are a floor, as the white prediction is for B).
    lag_cov_ug2 : (L,) ndarray
        c_1 ... c_L, μg² per channel (zero when not applied or without pairs).
    lag_pairs : (L,) ndarray of int
        Number of dwell pairs at each lag.
    covariance : (n, n) ndarray
        Covariance of the free unknowns under this model, reporting units:
        P_n Hᵀ W S W H P_n with P_n = (Hᵀ W H)⁻¹.
    """

    applied: bool
    wald: float
    threshold: float
    scale: float
    lag_cov_ug2: Array
    lag_pairs: Array
    covariance: Array

    def provenance(self) -> dict[str, Any]:
        """Return the calibration-file entry ``dwell_correlation``."""
        return {'dwell_correlation': {
            'applied': self.applied, 'wald': round(self.wald, 3),
            'threshold': round(self.threshold, 3), 'scale': round(self.scale, 4),
            'lag_cov_ug2': [round(float(c), 5) for c in self.lag_cov_ug2],
            'lag_pairs': [int(n) for n in self.lag_pairs]}}


def _lag_matrices(run: RunData, lags: int) -> list[Array]:
    """Return per lag m = 1..lags the (N, N) 0/1 matrix of dwells m apart on one face."""
    n = len(run.dwells)
    out = [np.zeros((n, n)) for _ in range(lags)]
    for j in sorted({d.face for d in run.dwells}):
        order = sorted((k for k, d in enumerate(run.dwells) if d.face == j),
                       key=lambda k: run.dwells[k].t_mid)
        for m in range(1, lags + 1):
            for a, b in zip(order[:-m], order[m:]):
                out[m - 1][a, b] = out[m - 1][b, a] = 1.0
    return out


def _block_diagonal(blocks: Array) -> Array:
    n = blocks.shape[0]
    out = np.zeros((3 * n, 3 * n))
    for k in range(n):
        out[3 * k:3 * k + 3, 3 * k:3 * k + 3] = blocks[k]
    return out


def dwell_correlation(run: RunData, estimate: Estimate, lags: int = CORRELATION_LAGS,
                      level: float = CORRELATION_LEVEL) -> DwellCorrelation:
    """
    Test the residuals for dependence between dwells; return the covariance of the estimate.

    The residuals e = M y of the weighted fit, M = I − H P_n Hᵀ W, have E[e eᵀ] = M S Mᵀ for
    the true output covariance S. With S = s R + Σ_m c_m (L_m ⊗ I₃) (R the weights'
    covariance, L_m the neighbours m apart) the quadratic forms eᵀ W e and eᵀ (L_m ⊗ I₃) e have
    expectations linear in θ = (s, c_1, ..., c_L): equating them to the observed ones gives the
    method-of-moments θ̂, unbiased whatever part of a correlated error the fit absorbed. Its
    covariance under independence (S = R; Var(eᵀAe, eᵀBe) = 2 tr(A C B C), C = M R Mᵀ) gives
    a Wald test; only a run that rejects independence gets the sandwich covariance
    P_n Hᵀ W S W H P_n, with s held at no less than 1 and the c_m refitted to it (shrunk, if
    needed, until S is positive semidefinite). A run of 28 dwells knows c_1 only to about
    40 % of a dwell's variance, so applying θ̂ everywhere would scatter the σ of
    independent data by as much.

    Parameters
    ----------
    run : RunData
        The dwells the estimate was made from (times and faces).
    estimate : Estimate
        Its Jacobian (3N, n), noise weights (N, 3, 3), residuals (N, 3) and free mask.
    lags : int
        L, the neighbour lags modelled (0: s alone).
    level : float
        Confidence level of the test, in (0, 1).

    Returns
    -------
    DwellCorrelation

    Raises
    ------
    NoiseEstimateError
        Shapes that disagree with the run, ``lags`` < 0 or ``level`` outside (0, 1).
    """
    if lags < 0:
        raise NoiseEstimateError(f'lags must be >= 0, got {lags}')
    if not 0.0 < level < 1.0:
        raise NoiseEstimateError(f'level must be in (0, 1), got {level!r}')
    n = len(run.dwells)
    free = np.asarray(estimate.free, dtype=bool)
    J = np.asarray(estimate.jacobian, dtype=float)
    W = np.asarray(estimate.noise_weights, dtype=float)
    e = np.asarray(estimate.residuals_ug, dtype=float).reshape(-1)
    if J.shape[0] != 3 * n or W.shape != (n, 3, 3) or e.shape != (3 * n,):
        raise NoiseEstimateError(f'estimate does not match the run: jacobian {J.shape}, '
                                 f'noise_weights {W.shape}, residuals {e.shape}, {n} dwells')
    H = J[:, free]
    Wf = _block_diagonal(W)
    Rf = _block_diagonal(np.linalg.inv(W))
    HtW = H.T @ Wf
    Pn = np.linalg.inv(HtW @ H)
    Pn = 0.5 * (Pn + Pn.T)
    M = np.eye(3 * n) - H @ Pn @ HtW
    G = [Rf]
    Q = [Wf]
    pairs = []
    for L in _lag_matrices(run, lags):
        pairs.append(int(L.sum() // 2))
        if pairs[-1]:
            G.append(np.kron(L, np.eye(3)).astype(np.float64))
            Q.append(G[-1])
    T = np.array([[float(np.sum(q * (M @ g @ M.T))) for g in G] for q in Q])
    obs = np.array([float(e @ q @ e) for q in Q])
    theta = np.linalg.lstsq(T, obs, rcond=None)[0]
    C0 = M @ Rf @ M.T
    QC = [q @ C0 for q in Q]
    cov_obs = np.array([[2.0 * float(np.sum(a.T * b)) for b in QC] for a in QC])
    Ti = np.linalg.pinv(T)
    d = theta - np.eye(len(theta))[0]
    wald = float(d @ np.linalg.pinv(Ti @ cov_obs @ Ti.T) @ d)
    threshold = float(chdtri(len(theta), 1.0 - level))
    c_full = np.zeros(lags)
    if wald < threshold:
        return DwellCorrelation(False, wald, threshold, 1.0, c_full, np.array(pairs), Pn)
    scale = max(1.0, float(theta[0]))
    c = np.linalg.lstsq(T[1:, 1:], obs[1:] - T[1:, 0] * scale, rcond=None)[0] \
        if len(theta) > 1 else np.zeros(0)

    def matrix(shrink: float) -> Array:
        return scale * Rf + sum((shrink * cm * g for cm, g in zip(c, G[1:])),
                                np.zeros_like(Rf))

    shrink = 1.0
    if len(c) and np.linalg.eigvalsh(matrix(1.0))[0] < 0.0:
        lo, hi = 0.0, 1.0
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if np.linalg.eigvalsh(matrix(mid))[0] >= 0.0 else (lo, mid)
        shrink = lo
    cov = Pn @ HtW @ matrix(shrink) @ HtW.T @ Pn
    c_full[[m for m in range(lags) if pairs[m]]] = shrink * c
    return DwellCorrelation(True, wald, threshold, scale, c_full, np.array(pairs),
                            0.5 * (cov + cov.T))
