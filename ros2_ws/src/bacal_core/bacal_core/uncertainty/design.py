"""The plan design tool (docs/method.md §6.4): the accuracy of a plan before it is run.

`predict_plan_accuracy` forms the consider covariance of a plan at a nominal block
(`covariance.covariance_at`), maps each contribution to the working envelope (`envelope`) and
the deterministic errors of unmodelled drift and encoder errors (`Systematics`) alongside.
"""

from dataclasses import dataclass, field
import math
from typing import Sequence

import numpy as np
import numpy.typing as npt

from bacal_core.model import Parameters, Stand
from bacal_core.parameters import DRIFT_NAMES, PARAMETER_NAMES
from bacal_core.run.plan import Plan
from bacal_core.uncertainty.covariance import (check_nonnegative, ConsiderCovariance,
                                               covariance_at, information, invert_information,
                                               noise_covariances, NoiseModel,
                                               observation_jacobian, output_slope, Priors)
from bacal_core.uncertainty.envelope import (bias_envelope, DEFAULT_CAPS_DEG, EnvelopeAccuracy,
                                             working_envelope_errors)
from bacal_core.units import ARCSEC, HOUR

Array = npt.NDArray[np.float64]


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
        check_nonnegative('settle_s', self.settle_s)
        check_nonnegative('remount_s', self.remount_s)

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
    dt_h = (t_mid - np.mean(t_mid)) / HOUR
    out = {}
    for ch, name in enumerate(DRIFT_NAMES):
        col = np.zeros((t_mid.size, 3))
        col[:, ch] = dt_h
        out[name] = col.ravel()
    return out


@dataclass(frozen=True)
class Systematics:
    """Deterministic errors of a plan (docs/method.md §6.2, §6.4), reported as envelope biases.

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
            dt_h = (t_mid - t_mid[0]) / HOUR
            out[f'drift {self.drift_ug_per_h:g}/h'] = [np.outer(dt_h, np.ones(3))
                                                       * self.drift_ug_per_h]
        for order, amp in enumerate(self.encoder_arcsec, start=1):
            if amp:
                out[f'enc {order}phi {amp:g}"'] = [
                    slope_ug_per_rad * (amp * ARCSEC * np.sin(order * phi + math.radians(deg))
                                        )[:, None] for deg in range(0, 360, 15)]
        return out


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
    """Predict the calibration accuracy of a plan before running it (docs/method.md §6.3-§6.4).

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
        Estimate a per-channel linear drift continuous over both faces (docs/method.md §4.1).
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
    base = [n for n in PARAMETER_NAMES if estimate_chi or n != 'chi']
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
