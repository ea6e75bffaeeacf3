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
"""

from dataclasses import dataclass, replace
import math
from typing import Any, Optional

import numpy as np
import numpy.typing as npt
from scipy.optimize import brentq

from bacal_core.method.kalman import face_design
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
