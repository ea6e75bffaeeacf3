"""The parameter table: every estimated parameter, one row each (docs/DESIGN.md section 2).

A row gives the name, the position in the parameter vector, the family (the block of the model
it belongs to, `FAMILIES`), the reporting unit and the proposed 1σ accuracy requirement of
docs/method.md §5.4. Every other name list, block slice, unit map and requirement map of bacal_core
derives from this table: `PARAMETER_NAMES`, `INDEX`, `BLOCKS`, `REPORT_UNITS`, `REQUIREMENTS`,
`INTRINSIC_NAMES` and `COMPENSATION_NAMES`.

The 24 parameters come first, in the order used everywhere (vectors, covariance, Jacobians).
Optional extensions are appended after ``chi`` when enabled: linear drift rates d_x, d_y, d_z
(`DRIFT_NAMES`, ug/h) and per-face bias jumps relative to face 1 (`jump_names`, ug).

A new model term is a new family in `FAMILIES` (vector order) plus its use in
``model.block_output``; the slices, names and units follow from here.
"""

from dataclasses import dataclass
from typing import Sequence, Union

import numpy as np
import numpy.typing as npt

from bacal_core.units import ARCSEC, UG, UNIT_SCALE

Number = Union[float, npt.NDArray[np.float64]]


@dataclass(frozen=True)
class Family:
    """
    One block of the parameter vector.

    Attributes
    ----------
    name : str
        Block name, the same as the `model.Parameters` property that returns it.
    names : tuple of str
        Its parameters, in vector order.
    unit : str
        Reporting unit (a key of `units.UNIT_SCALE`).
    requirements : tuple of float
        Proposed 1σ requirement of each parameter (docs/method.md §5.4), reporting units.
    role : {'intrinsic', 'mounting', 'stand'}
        Intrinsic: a property of the block, applied by the INS compensation; mounting: the
        block-to-stand rotation, also applied by the compensation; stand: a property of the stand
        set-up, estimated alongside but without effect on the compensated force.
    meaning : str
        What the block is, with its internal unit.

    """

    name: str
    names: tuple[str, ...]
    unit: str
    requirements: tuple[float, ...]
    role: str
    meaning: str


@dataclass(frozen=True)
class Parameter:
    """One estimated parameter: a row of the table (see `PARAMETERS`)."""

    name: str
    index: int
    family: str
    unit: str
    requirement: float


#: The blocks of the parameter vector, in vector order.
FAMILIES: tuple[Family, ...] = (
    Family('b', ('b_x', 'b_y', 'b_z'), 'ug', (2.0, 2.0, 3.0), 'intrinsic', 'biases, g0'),
    Family('m', ('m_x', 'm_y', 'm_z'), 'ppm', (5.0, 5.0, 5.0), 'intrinsic',
           'scale-factor errors, dimensionless'),
    Family('eta', ('eta_xy', 'eta_xz', 'eta_yz'), 'arcsec', (1.0, 1.0, 1.0), 'intrinsic',
           'non-orthogonality angles of the sensitive axes, rad'),
    Family('k', ('k_x', 'k_y', 'k_z'), 'ug/g2', (5.0, 5.0, 5.0), 'intrinsic',
           'quadratic nonlinearities, 1/g0'),
    Family('k_cross', ('k_xy', 'k_xz', 'k_yx', 'k_yz', 'k_zx', 'k_zy'), 'ug/g2',
           (10.0, 5.0, 10.0, 5.0, 5.0, 5.0), 'intrinsic', 'cross-couplings k_il, 1/g0'),
    Family('e', ('e_x', 'e_y', 'e_z'), 'arcsec', (0.5, 0.5, 1.5), 'mounting',
           'small mounting rotation after the nominal orientation R_n, rad'),
    Family('beta', ('beta_x', 'beta_y'), 'arcsec', (1.0, 1.0), 'stand',
           'face-2 inter-face errors in the vertical planes, rad'),
    Family('chi', ('chi',), 'arcsec', (1.0,), 'stand', 'elevation of the table axis, rad'),
)


def _rows() -> tuple[Parameter, ...]:
    rows: list[Parameter] = []
    for family in FAMILIES:
        for name, requirement in zip(family.names, family.requirements, strict=True):
            rows.append(Parameter(name, len(rows), family.name, family.unit, requirement))
    return tuple(rows)


#: The 24 estimated parameters, in vector order.
PARAMETERS: tuple[Parameter, ...] = _rows()
PARAMETER_NAMES: tuple[str, ...] = tuple(p.name for p in PARAMETERS)
N_PARAMETERS = len(PARAMETERS)
INDEX: dict[str, int] = {p.name: p.index for p in PARAMETERS}
FAMILY: dict[str, Family] = {f.name: f for f in FAMILIES}
#: Family name -> its slice of the parameter vector.
BLOCKS: dict[str, slice] = {
    f.name: slice(INDEX[f.names[0]], INDEX[f.names[-1]] + 1) for f in FAMILIES}
#: Parameters of the block itself (b, m, eta, k, k_cross): what the compensation inverts.
INTRINSIC_NAMES: tuple[str, ...] = tuple(
    p.name for p in PARAMETERS if FAMILY[p.family].role == 'intrinsic')
INTRINSIC = slice(INDEX[INTRINSIC_NAMES[0]], INDEX[INTRINSIC_NAMES[-1]] + 1)
#: Parameters that change the compensated specific force (intrinsic + mounting e).
COMPENSATION_NAMES: tuple[str, ...] = tuple(
    p.name for p in PARAMETERS if FAMILY[p.family].role in ('intrinsic', 'mounting'))
#: Proposed 1σ requirements of docs/method.md §5.4, reporting units.
REQUIREMENTS: dict[str, float] = {p.name: p.requirement for p in PARAMETERS}
#: Design target per horizontal channel, 1σ (docs/method.md §5.4): 1″·g₀ in the ±10° cap, 2″·g₀ in
#: the ±45° cap, μg.
ENVELOPE_TARGETS_UG: dict[float, float] = {10.0: ARCSEC / UG, 45.0: 2.0 * ARCSEC / UG}

#: Linear drift rates per channel (extension), reported in ug/h, internally g0/s.
DRIFT_NAMES: tuple[str, ...] = ('d_x', 'd_y', 'd_z')
DRIFT_UNIT = 'ug/h'
#: Unit of a per-face bias jump (extension).
JUMP_UNIT = 'ug'
#: Faces whose bias jumps have a reporting unit (the stand has two faces; 3 for a third set-up).
JUMP_FACES: tuple[int, ...] = (2, 3)


def jump_names(face: int) -> tuple[str, str, str]:
    """Return the names of the bias jumps of ``face`` relative to face 1 (extension)."""
    if not isinstance(face, int) or face < 2:
        raise ValueError(f'face must be an integer >= 2 for a bias jump, got {face!r}')
    return (f'jump{face}_b_x', f'jump{face}_b_y', f'jump{face}_b_z')


#: Reporting unit of each parameter (24 plus the extensions).
REPORT_UNITS: dict[str, str] = {
    **{p.name: p.unit for p in PARAMETERS},
    **dict.fromkeys(DRIFT_NAMES, DRIFT_UNIT),
    **{n: JUMP_UNIT for face in JUMP_FACES for n in jump_names(face)},
}
#: internal = report * REPORT_SCALE[name].
REPORT_SCALE: dict[str, float] = {name: UNIT_SCALE[u] for name, u in REPORT_UNITS.items()}


def _scale(name: str) -> float:
    try:
        return REPORT_SCALE[name]
    except KeyError:
        raise KeyError(f'unknown parameter name {name!r}; known: {", ".join(REPORT_SCALE)}') \
            from None


def to_report(name: str, value: Number) -> Number:
    """Convert ``value`` of parameter ``name`` from internal to reporting units."""
    return value / _scale(name)


def from_report(name: str, value: Number) -> Number:
    """Convert ``value`` of parameter ``name`` from reporting to internal units."""
    return value * _scale(name)


def report_scale_vector(names: Sequence[str]) -> npt.NDArray[np.float64]:
    """
    Return the scale factors of ``names`` as a vector.

    Returns
    -------
    scale : (n,) ndarray
        internal = report * scale, element-wise.

    """
    return np.array([_scale(name) for name in names], dtype=float)
