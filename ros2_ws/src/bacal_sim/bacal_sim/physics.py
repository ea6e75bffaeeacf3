"""Truth physics of the virtual stand: block output, noise, bias processes, table angle error.

The stand geometry (eq. 1.1) and the block model (eq. 2.1) are ``bacal_core.model``; this
module adds the error sources the estimator does not model: the orientation-dependent torsion
bending (docs/method.md §7.2), white noise with a flicker floor (§6.1), linear bias drift and
turn-on repeatability per power-on, settling transients after each turn (§7.3) and the table's
periodic angle error (§6.4). Internal units are those of the estimator: accelerations in g0,
angles in rad, times in s.
"""

from dataclasses import dataclass
import math

import numpy as np
import numpy.typing as npt
from scipy.signal import lfilter

from bacal_core.geometry import exp_so3
from bacal_core.model import block_output, Parameters, specific_force_block, Stand
from bacal_core.units import ARCSEC, G0, PPM, UG
from bacal_sim.scenario import NoiseConfig, Scenario, TorsionConfig, TransientConfig

Array = npt.NDArray[np.float64]

#: Output (torsion) axes OA_i in the block frame O (docs/method.md §7.2: all OA horizontal at
#: level): X has OA = +y, Y has OA = -x, Z has OA = +y.
OUTPUT_AXES = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
#: Specific force direction of the block while the operator holds it (re-mount, power kept).
IN_HAND_DIRECTION = np.array([math.sin(math.radians(30.0)), 0.0, math.cos(math.radians(30.0))])
#: Extra white noise of the block in the operator's hands [g0, per sample].
IN_HAND_NOISE = 1e-3
#: Spacing factor of the flicker components' time constants and how far they reach below and
#: above the flat band: the floor is flat to -5 %/+2 % inside the band and rolls off above it
#: (to 0.55 B² at 10x the band's top), so dwells far apart in time are nearly independent.
FLICKER_SPACING = math.sqrt(10.0)
FLICKER_REACH_LOW = 30.0
FLICKER_REACH_HIGH = 3.0


def truth_stand(scenario: Scenario) -> Stand:
    """Return the true stand (γ, Δ, λ₁, λ₂, G) of a scenario as a model ``Stand``."""
    s = scenario.stand
    return Stand.from_report(gamma_deg=s.gamma_deg, delta_arcsec=s.delta_arcsec,
                             level_arcsec=s.level_arcsec, g_local_mps2=s.g_local_mps2)


def known_stand(scenario: Scenario) -> Stand:
    """Return the stand as the estimator is told it (attested Δ, level readings, local g)."""
    s = scenario.stand
    return Stand.from_report(gamma_deg=s.gamma_deg, delta_arcsec=s.known_delta_arcsec,
                             level_arcsec=s.known_level_arcsec,
                             g_local_mps2=s.known_g_local_mps2)


def nominal_rotation(mounting_nominal_deg: npt.ArrayLike) -> Array:
    """Return R_n = Exp(θ) for the nominal mounting rotation vector θ given in degrees.

    Parameters
    ----------
    mounting_nominal_deg : (3,) array_like
        Rotation vector of C_{F1<-O} before Exp(e) [deg].

    Returns
    -------
    R_n : (3, 3) ndarray
    """
    theta = np.radians(np.asarray(mounting_nominal_deg, dtype=float))
    if theta.shape != (3,):
        raise ValueError(f'mounting_nominal_deg must have 3 elements, got {theta.shape}')
    return exp_so3(theta)


def truth_parameters(scenario: Scenario) -> Parameters:
    """Return the true 24 parameters (internal units) with the scenario's nominal R_n."""
    return Parameters.from_report(scenario.parameters,
                                  R_n=nominal_rotation(scenario.mounting_nominal_deg))


def torsion_shape(s: npt.ArrayLike, shape: str) -> Array:
    """Return w(s) of docs/method.md §7.2 for OA loads ``s`` (dimensionless, |s| ≤ 1).

    Parameters
    ----------
    s : array_like
        OA load s_O = OA·f/g.
    shape : str
        'quad' (s²), 'quartic' (s⁴) or 'threshold' (max(0, |s| − s*)² / (1 − s*)², s* = sin 45°).

    Returns
    -------
    w : ndarray, same shape as ``s``
    """
    a = np.asarray(s, dtype=float)
    if shape == 'quad':
        return a ** 2
    if shape == 'quartic':
        return a ** 4
    if shape == 'threshold':
        s_star = math.sin(math.radians(45.0))
        return np.maximum(0.0, np.abs(a) - s_star) ** 2 / (1.0 - s_star) ** 2
    raise ValueError(f'shape must be quad, quartic or threshold, got {shape!r}')


def torsion_output(f_O: npt.ArrayLike, params: Parameters, torsion: TorsionConfig,
                   g_ratio: float) -> Array:
    """Return the block output of eq. 7.1 (eq. 2.1 plus torsion bending).

    y_i = b_i + B1_i s_i + B2_i w(s_i) + (1 + m_i + S2_i w(s_i)) [u_i + n_i(u) + Ξ_i s_i² g],
    u = A f, s_i = OA_i·f/g. With ``torsion.enabled`` false this is ``block_output`` exactly.

    Parameters
    ----------
    f_O : (N, 3) array_like
        Specific force in the block frame [g0].
    params : Parameters
        Constant-coefficient part (b, m, η, k, k_il).
    torsion : TorsionConfig
        B1, B2 [μg], S2 [ppm], Ξ [arcsec], shape.
    g_ratio : float
        g_loc / g0, the magnitude of f.

    Returns
    -------
    y : (N, 3) ndarray
        Output [g0].
    """
    y = block_output(f_O, params)
    if not torsion.enabled:
        return y
    f = np.atleast_2d(np.asarray(f_O, dtype=float))
    s = f @ OUTPUT_AXES.T / g_ratio
    w = torsion_shape(s, torsion.shape)
    core = (y - params.b) / (1.0 + params.m)
    xi = np.asarray(torsion.xi_arcsec) * ARCSEC
    return (params.b + np.asarray(torsion.b1_ug) * UG * s + np.asarray(torsion.b2_ug) * UG * w
            + (1.0 + params.m + np.asarray(torsion.s2_ppm) * PPM * w)
            * (core + xi * s ** 2 * g_ratio))


class BlockTruth:
    """The block on the bracket: noise-free output as a function of the true table angle.

    Parameters
    ----------
    scenario : Scenario
        Supplies the true parameters, R_n, the true stand and the torsion option.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.stand = truth_stand(scenario)
        self.params = truth_parameters(scenario)
        self.torsion = scenario.torsion

    def specific_force(self, phi: npt.ArrayLike, face: int) -> Array:
        """Return f^O (eq. 1.1) at true table angles ``phi`` [rad] on ``face``, (N, 3) [g0]."""
        p = self.params
        return specific_force_block(phi, face, self.stand, p.R_n, p.e, p.beta, p.chi)

    def output(self, phi: npt.ArrayLike, face: int) -> Array:
        """Return the noise-free output y at true angles ``phi`` [rad], (N, 3) [g0].

        ``face`` 0 means the block is off the bracket in the operator's hands: a fixed attitude
        30° from upright (the estimator must not use these data).
        """
        if face == 0:
            n = np.atleast_1d(np.asarray(phi, dtype=float)).shape[0]
            f = np.tile(IN_HAND_DIRECTION * self.stand.g_ratio, (n, 1))
        else:
            f = self.specific_force(phi, face)
        return torsion_output(f, self.params, self.torsion, self.stand.g_ratio)


def ou_allan_variance(T: npt.ArrayLike, tau: float) -> Array:
    """Return the Allan variance of a unit-variance first-order Gauss-Markov process.

    σ²_A(T) = (τ/T)² (2T/τ − 3 + 4 e^(−T/τ) − e^(−2T/τ)).

    Parameters
    ----------
    T : array_like
        Averaging times [s], > 0.
    tau : float
        Correlation time [s], > 0.

    Returns
    -------
    ndarray
        Allan variance per unit process variance, same shape as ``T``.
    """
    t = np.asarray(T, dtype=float)
    x = t / tau
    small = x < 1e-3
    xs = np.where(small, 1.0, x)
    full = (2.0 * xs - 3.0 + 4.0 * np.exp(-xs) - np.exp(-2.0 * xs)) / xs ** 2
    return np.where(small, 2.0 * x / 3.0, full)


class BlockNoise:
    """White noise plus a flicker floor, per channel, generated sample by sample.

    The flicker part is a sum of first-order Gauss-Markov processes with time constants spaced
    by √10 from band[0]/30 (but at least two samples) to band[1]·3, of equal variance scaled so
    that the Allan variance of the total is σ²(T) = N²/T + B² (docs/method.md §6.1) inside the band
    (geometric mean over the band; within -5 %/+2 % across it); above the band it rolls off, so
    the floor does not turn into a bias wander over the whole run. State carries across calls,
    so consecutive batches form one stream.

    Parameters
    ----------
    noise : NoiseConfig
        N [μg·√s], B [μg], band [s].
    rate_hz : float
        Sample rate [Hz].
    rng : numpy.random.Generator
        Source of randomness (seed it for reproducible runs).
    """

    def __init__(self, noise: NoiseConfig, rate_hz: float, rng: np.random.Generator) -> None:
        if not rate_hz > 0.0:
            raise ValueError(f'rate_hz must be > 0, got {rate_hz!r}')
        self.rate_hz = float(rate_hz)
        self.rng = rng
        self.white = np.asarray(noise.white_ug_rtsec) * UG
        self.floor = np.asarray(noise.flicker_ug) * UG
        lo, hi = noise.flicker_band_s
        self.band = (lo, hi)
        dt = 1.0 / self.rate_hz
        first = max(lo / FLICKER_REACH_LOW, 2.0 * dt)
        count = int(math.ceil(math.log(hi * FLICKER_REACH_HIGH / first, FLICKER_SPACING))) + 1
        self.taus = first * FLICKER_SPACING ** np.arange(count)
        grid = np.geomspace(lo, hi, 41)
        unit = sum(ou_allan_variance(grid, t) for t in self.taus)
        self.component_var = self.floor ** 2 / float(np.exp(np.mean(np.log(unit))))
        self.a = np.exp(-dt / self.taus)
        self.state = (rng.standard_normal((count, 3))
                      * np.sqrt(self.component_var)[None, :])

    def allan_variance(self, T: npt.ArrayLike) -> Array:
        """Return the model Allan variance at averaging times ``T`` [s], shape (len(T), 3) [g0²].

        This is the exact value of the generated process (white part N²/T plus the sum of the
        Gauss-Markov components), N²/T + B² within -5 %/+2 % of B² inside the band.
        """
        t = np.atleast_1d(np.asarray(T, dtype=float))
        flicker = sum(ou_allan_variance(t, tau) for tau in self.taus)
        return (self.white[None, :] ** 2 / t[:, None]
                + np.asarray(flicker)[:, None] * self.component_var[None, :])

    def sample(self, n: int) -> Array:
        """Return the next ``n`` samples, (n, 3) [g0].

        The draws are made sample by sample, so the stream does not depend on how it is cut
        into batches: a seed gives the same noise whatever the caller's tick.
        """
        if n <= 0:
            return np.zeros((0, 3))
        draws = self.rng.standard_normal((n, 1 + len(self.taus), 3))
        out = draws[:, 0, :] * (self.white * math.sqrt(self.rate_hz))
        for k, a in enumerate(self.a):
            drive = draws[:, 1 + k, :] * np.sqrt(self.component_var * (1 - a * a))
            y, _ = lfilter([1.0], [1.0, -a], drive, axis=0, zi=(a * self.state[k])[None, :])
            self.state[k] = y[-1]
            out += y
        return out


@dataclass
class _Kick:
    t: float
    value: Array


class BiasProcess:
    """Bias changes on top of the constant b: drift, turn-on offsets and settling transients.

    offset(t) = d·t + o_p + Σ transient, where d is the linear drift from t = 0, o_p the turn-on
    offset of the current power-on (zero for the first one: the scenario's b is the bias of that
    power-on), and after a turn of size Δφ ending at t_k the bias settles as
    −Δb_ss·min(1, |Δφ|/ref)·e^(−(t − t_k)/τ) (docs/method.md §7.3: Δb(t) = Δb_ss (1 − e^(−t/τ))
    relative to the value right after the turn, settling at the calibrated bias).

    Parameters
    ----------
    noise : NoiseConfig
        Drift [μg/h] and turn-on repeatability [μg, 1σ].
    transient : TransientConfig
        τ [s], Δb_ss [μg], reference turn [deg].
    rng : numpy.random.Generator
        Draws the turn-on offsets.
    """

    def __init__(self, noise: NoiseConfig, transient: TransientConfig,
                 rng: np.random.Generator) -> None:
        self.drift = np.asarray(noise.drift_ug_per_h) * UG / 3600.0
        self.turn_on_sigma = np.asarray(noise.turn_on_ug) * UG
        self.transient = transient
        self.rng = rng
        self.turn_on = np.zeros(3)
        self.power_ons = 0
        self.kicks: list[_Kick] = []
        self.turn_on_history: list[Array] = []

    def power_on(self) -> Array:
        """Start a power-on: the first keeps the scenario bias, later ones draw a new offset."""
        if self.power_ons > 0:
            self.turn_on = self.rng.standard_normal(3) * self.turn_on_sigma
        self.power_ons += 1
        self.turn_on_history.append(self.turn_on.copy())
        return self.turn_on

    def transient_at(self, t: npt.ArrayLike) -> Array:
        """Return the settling-transient part at times ``t`` [s], (N, 3) [g0]."""
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.zeros((tt.shape[0], 3))
        if not self.kicks:
            return out
        starts = np.array([k.t for k in self.kicks])
        values = np.array([k.value for k in self.kicks])
        idx = np.searchsorted(starts, tt, side='right') - 1
        have = idx >= 0
        age = tt[have] - starts[idx[have]]
        out[have] = values[idx[have]] * np.exp(-age / self.transient.tau_s)[:, None]
        return out

    def kick(self, t: float, turn_deg: float) -> None:
        """Record the end of a turn of ``turn_deg`` at time ``t`` [s] (times must not go back)."""
        if self.kicks and t < self.kicks[-1].t:
            raise ValueError(f'kick at t={t!r} s is before the previous one at '
                             f'{self.kicks[-1].t!r} s')
        scale = min(1.0, abs(turn_deg) / self.transient.reference_turn_deg)
        now = self.transient_at([t])[0]
        self.kicks.append(_Kick(t, now - np.asarray(self.transient.delta_b_ss_ug) * UG * scale))
        if len(self.kicks) > 64:
            del self.kicks[:-64]

    def offset(self, t: npt.ArrayLike) -> Array:
        """Return the total bias offset at times ``t`` [s], (N, 3) [g0]."""
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        return tt[:, None] * self.drift + self.turn_on + self.transient_at(tt)


def periodic_angle_error(phi: npt.ArrayLike, e1: float, alpha1: float, e2: float,
                         alpha2: float) -> Array:
    """Return the table's periodic angle error δφ = e1 sin(φ + α1) + e2 sin(2φ + α2).

    Parameters
    ----------
    phi : array_like
        True table angle [rad].
    e1, e2 : float
        Amplitudes of the first and second harmonic [rad].
    alpha1, alpha2 : float
        Phases [rad].

    Returns
    -------
    ndarray
        δφ [rad], same shape as ``phi``; reading = true angle + δφ.
    """
    p = np.asarray(phi, dtype=float)
    return e1 * np.sin(p + alpha1) + e2 * np.sin(2.0 * p + alpha2)


def output_to_mps2(y: npt.ArrayLike) -> Array:
    """Return outputs given in g0 as m/s² (the wire unit)."""
    return np.asarray(y, dtype=float) * G0
