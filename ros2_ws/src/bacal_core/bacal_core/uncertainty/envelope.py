"""Working-envelope accuracy (docs/method.md §6.3): parameter covariance to compensated error.

A parameter covariance is mapped to the 1σ calibration-induced error of the compensated
stand-frame specific force (`compensation.Compensator`) over tilt caps about level, per axis:
the maximum and the solid-angle RMS over each cap.
"""

from dataclasses import dataclass
import math
from typing import Mapping, Sequence

import numpy as np
import numpy.typing as npt

from bacal_core.compensation import Compensator
from bacal_core.model import block_output, Parameters
from bacal_core.parameters import COMPENSATION_NAMES, INDEX, PARAMETER_NAMES, REPORT_SCALE
from bacal_core.uncertainty.covariance import CovarianceError
from bacal_core.units import ARCSEC, G0, UG

Array = npt.NDArray[np.float64]

#: One μg in m/s².
UG_MPS2 = UG * G0
#: Tilt caps of docs/method.md §6.3, deg.
DEFAULT_CAPS_DEG: tuple[float, ...] = (10.0, 45.0)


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
    """Return G = ∂f̂^O/∂p̂ of the compensated stand-frame force (docs/method.md §6.3).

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
    """Map several parameter covariances to the working envelope (docs/method.md §6.3).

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


def bias_envelope(dp: Array, params: Parameters, names: Sequence[str],
                  caps_deg: Sequence[float], g_ratio: float) -> dict[float, EnvelopeAccuracy]:
    """Return the max and RMS over each cap of |G δp|, a deterministic parameter error."""
    out = {}
    for cap in caps_deg:
        up, w = cap_directions(float(cap))
        err = np.abs(envelope_jacobian(up * g_ratio, params, names) @ dp)
        out[float(cap)] = EnvelopeAccuracy(float(cap), err.max(axis=0), np.sqrt(w @ err ** 2))
    return out
