"""The classical baseline: a full-sphere tumble calibration, and the error both are judged by.

The baseline (docs/method.md §7.4) is an IEEE Std 1293 style multi-position calibration: the
block is turned through 360° about a horizontal axis in equal steps with its x, y and z axes
along that axis in turn (72 positions at 15°), on an error-free fixture, and the 18 intrinsic
parameters of eq. 2.1 plus the alignment C_k are fitted to the averaged outputs by ordinary
least squares (Levenberg-Marquardt, started from a linear fit and its polar decomposition).

Both methods are judged by `compensated_error`: the truth output at stand-frame attitudes over a
tilt cap, compensated with the estimated parameters as the INS would (`compensation`), minus the
true specific force. The truth output is a callable, so any truth model plugs in (the torsion
bending of docs/method.md §7 lives in bacal_sim).
"""

from typing import Callable

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from bacal_core.compensation import Compensator
from bacal_core.geometry import exp_so3, polar
from bacal_core.model import block_output, Parameters
from bacal_core.parameters import BLOCKS, INTRINSIC, INTRINSIC_NAMES, REPORT_SCALE
from bacal_core.uncertainty.envelope import cap_directions, EnvelopeAccuracy
from bacal_core.units import ARCSEC, G0, UG

Array = npt.NDArray[np.float64]
#: Truth output of the block for block-frame specific forces: (N, 3) g0 -> (N, 3) g0.
BlockOutput = Callable[[Array], Array]

_SCALE = np.array([REPORT_SCALE[n] for n in INTRINSIC_NAMES])


def tumble_attitudes(step_deg: float = 15.0) -> tuple[Array, Array, Array]:
    """Return the positions of the tumble: the axis along the table axis and the turn angle.

    Parameters
    ----------
    step_deg : float
        Step of the 360° turn, deg; must divide 360.

    Returns
    -------
    axis : (N,) ndarray of int
        Block axis (0 x, 1 y, 2 z) along the horizontal table axis, N = 3 · 360 / step.
    theta : (N,) ndarray
        Turn angle, rad.
    up : (N, 3) ndarray
        Unit 'up' direction in the fixture (stand) frame at each position.
    """
    count = 360.0 / step_deg
    if not (np.isfinite(step_deg) and step_deg > 0 and abs(count - round(count)) < 1e-9):
        raise ValueError(f'step_deg must divide 360, got {step_deg!r}')
    theta1 = np.radians(np.arange(round(count)) * step_deg)
    axis = np.repeat([0, 1, 2], theta1.size)
    theta = np.tile(theta1, 3)
    return axis, theta, _up(axis, theta)


def _up(axis: Array, theta: Array) -> Array:
    s, c, z = np.sin(theta), np.cos(theta), np.zeros_like(theta)
    per_axis = {0: np.stack([z, s, c], 1), 1: np.stack([-s, z, c], 1), 2: np.stack([c, s, z], 1)}
    return np.where((axis == 0)[:, None], per_axis[0],
                    np.where((axis == 1)[:, None], per_axis[1], per_axis[2]))


def synthesize_tumble(output: BlockOutput, C_true: Array, g_true: float,
                      rng: np.random.Generator, sigma_a_ug: float, sigma_phi_arcsec: float,
                      step_deg: float = 15.0) -> tuple[Array, Array]:
    """Return the nominal fixture-frame up directions and the averaged outputs of a tumble.

    Parameters
    ----------
    output : callable (N, 3) g0 -> (N, 3) g0
        Noise-free truth output at block-frame forces.
    C_true : (3, 3) ndarray
        True alignment C_{O<-O_k} of the block in the fixture (stand) frame.
    g_true : float
        True local gravity over g0.
    rng : numpy.random.Generator
        Noise source (seed it).
    sigma_a_ug : float
        White noise of each averaged output, μg.
    sigma_phi_arcsec : float
        Noise of the turn angle, arcsec.
    step_deg : float
        Step of the turn, deg.

    Returns
    -------
    up : (N, 3) ndarray
        The nominal up directions (what the fit is told).
    y : (N, 3) ndarray
        Averaged outputs, g0.
    """
    axis, theta, up = tumble_attitudes(step_deg)
    true_up = _up(axis, theta + sigma_phi_arcsec * ARCSEC * rng.standard_normal(theta.size))
    y = np.asarray(output(true_up * g_true @ C_true), dtype=float)
    return up, y + sigma_a_ug * UG * rng.standard_normal(y.shape)


def fit_tumble(up: Array, y: Array, g_told: float) -> tuple[Parameters, Array]:
    """Fit the 18 intrinsic parameters and C_k to tumble outputs by ordinary least squares.

    Parameters
    ----------
    up : (N, 3) ndarray
        Fixture-frame up directions.
    y : (N, 3) ndarray
        Averaged outputs, g0.
    g_told : float
        Local gravity over g0 as the calibration is told it.

    Returns
    -------
    params : Parameters
        Intrinsic parameters (the mounting part zero), internal units.
    C : (3, 3) ndarray
        Fitted alignment C_{O<-O_k}.

    Raises
    ------
    ValueError
        The outputs are not a scaled rotation of the forces, or the fit did not converge.
    """
    f = np.asarray(up, dtype=float) * g_told
    X = np.c_[np.ones(len(f)), f]
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    _, U = polar(coef[1:].T)
    C0 = U.T
    x0 = np.zeros(len(INTRINSIC_NAMES) + 3)
    x0[BLOCKS['b']] = coef[0] / _SCALE[BLOCKS['b']]

    def unpack(x: Array) -> tuple[Parameters, Array]:
        q = Parameters.zeros()
        q.vector[INTRINSIC] = x[:len(INTRINSIC_NAMES)] * _SCALE
        return q, C0 @ exp_so3(x[len(INTRINSIC_NAMES):] * ARCSEC)

    def residual(x: Array) -> Array:
        q, C = unpack(x)
        return ((block_output(f @ C, q) - y) / UG).ravel()

    fit = least_squares(residual, x0, method='lm', xtol=1e-14, ftol=1e-14)
    if not fit.success:
        raise ValueError(f'tumble fit did not converge: {fit.message}')
    return unpack(fit.x)


def compensated_error(params_hat: Parameters, C_hat: Array, output: BlockOutput,
                      C_true: Array, up: Array, g_ratio: float) -> Array:
    """Return the compensated stand-frame force minus the true force at attitudes ``up``, μg.

    Parameters
    ----------
    params_hat : Parameters
        Estimated intrinsic parameters (internal units).
    C_hat : (3, 3) ndarray
        Estimated alignment C_{O<-O_k}.
    output : callable (N, 3) g0 -> (N, 3) g0
        Noise-free truth output at block-frame forces.
    C_true : (3, 3) ndarray
        True alignment.
    up : (M, 3) ndarray
        Stand-frame up directions.
    g_ratio : float
        True local gravity over g0.

    Returns
    -------
    (M, 3) ndarray
        Error per attitude and stand axis x, y, z, μg.
    """
    f = np.asarray(up, dtype=float) * g_ratio
    y = np.asarray(output(f @ C_true), dtype=float) * G0
    return (Compensator(params_hat, C_hat).stand_frame(y) / G0 - f) / UG


def cap_error(params_hat: Parameters, C_hat: Array, output: BlockOutput, C_true: Array,
              cap_deg: float, g_ratio: float) -> EnvelopeAccuracy:
    """Return the max and solid-angle RMS per axis of `compensated_error` over a tilt cap, μg.

    The cap is sampled as in `envelope.cap_directions`; the figures are of the actual error,
    not of a 1σ.
    """
    up, w = cap_directions(cap_deg)
    err = compensated_error(params_hat, C_hat, output, C_true, up, g_ratio)
    return EnvelopeAccuracy(float(cap_deg), np.abs(err).max(axis=0), np.sqrt(w @ err ** 2))
