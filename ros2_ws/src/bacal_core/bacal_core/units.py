"""Units, the parameter vector order and internal <-> reporting scaling (DESIGN.md section 2).

Internally accelerations are in units of g0 (biases too), scale errors are dimensionless,
angles are in rad and nonlinearities in 1/g0. Reporting units are ug, ppm, arcsec and ug/g2.
Optional extension parameters (drift, per-face bias jumps) are appended after ``chi``.
"""

import math
from typing import Union

import numpy as np
import numpy.typing as npt

#: Standard gravity, m/s^2 (exact).
G0 = 9.80665
#: One arcsecond in rad.
ARCSEC = math.pi / (180.0 * 3600.0)
#: One micro-g in internal acceleration units (g0).
UG = 1e-6
#: One part per million, dimensionless.
PPM = 1e-6
#: One hour in seconds.
HOUR = 3600.0

#: The 24 estimated parameters, in the order used everywhere (vectors, covariance, Jacobians).
PARAMETER_NAMES: tuple[str, ...] = (
    'b_x', 'b_y', 'b_z',
    'm_x', 'm_y', 'm_z',
    'eta_xy', 'eta_xz', 'eta_yz',
    'k_x', 'k_y', 'k_z',
    'k_xy', 'k_xz', 'k_yx', 'k_yz', 'k_zx', 'k_zy',
    'e_x', 'e_y', 'e_z',
    'beta_x', 'beta_y',
    'chi',
)
N_PARAMETERS = len(PARAMETER_NAMES)
INDEX: dict[str, int] = {name: i for i, name in enumerate(PARAMETER_NAMES)}

#: Linear drift rates per channel (extension), reported in ug/h, internally g0/s.
DRIFT_NAMES: tuple[str, ...] = ('d_x', 'd_y', 'd_z')


def jump_names(face: int) -> tuple[str, str, str]:
    """Return the names of the bias jumps of ``face`` relative to face 1 (extension)."""
    if not isinstance(face, int) or face < 2:
        raise ValueError(f'face must be an integer >= 2 for a bias jump, got {face!r}')
    return (f'jump{face}_b_x', f'jump{face}_b_y', f'jump{face}_b_z')


_UNIT_SCALE: dict[str, tuple[str, float]] = {
    'b': ('ug', UG),
    'm': ('ppm', PPM),
    'eta': ('arcsec', ARCSEC),
    'k': ('ug/g2', UG),
    'e': ('arcsec', ARCSEC),
    'beta': ('arcsec', ARCSEC),
    'chi': ('arcsec', ARCSEC),
    'd': ('ug/h', UG / HOUR),
}


def _family(name: str) -> str:
    if name.startswith('jump') and name.endswith(('_b_x', '_b_y', '_b_z')):
        return 'b'
    return name.split('_')[0]


_ALL_NAMES = PARAMETER_NAMES + DRIFT_NAMES + jump_names(2) + jump_names(3)

#: Reporting unit of each parameter (24 plus the extensions).
REPORT_UNITS: dict[str, str] = {name: _UNIT_SCALE[_family(name)][0] for name in _ALL_NAMES}
#: internal = report * REPORT_SCALE[name].
REPORT_SCALE: dict[str, float] = {name: _UNIT_SCALE[_family(name)][1] for name in _ALL_NAMES}

Number = Union[float, npt.NDArray[np.float64]]


def _scale(name: str) -> float:
    try:
        return REPORT_SCALE[name]
    except KeyError:
        raise KeyError(f'unknown parameter name {name!r}; known: {", ".join(_ALL_NAMES)}') \
            from None


def to_report(name: str, value: Number) -> Number:
    """Convert ``value`` of parameter ``name`` from internal to reporting units."""
    return value / _scale(name)


def from_report(name: str, value: Number) -> Number:
    """Convert ``value`` of parameter ``name`` from reporting to internal units."""
    return value * _scale(name)


def report_scale_vector(names: 'tuple[str, ...] | list[str]') -> npt.NDArray[np.float64]:
    """
    Return the scale factors of ``names`` as a vector.

    Returns
    -------
    scale : (n,) ndarray
        internal = report * scale, element-wise.

    """
    return np.array([_scale(name) for name in names], dtype=float)
