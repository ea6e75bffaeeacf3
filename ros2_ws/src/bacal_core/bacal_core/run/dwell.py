"""Averaged dwells and run data: what run logic hands to the estimator (DESIGN.md section 3)."""

from dataclasses import dataclass, field
import math
from typing import Any

import numpy as np
import numpy.typing as npt

from bacal_core.model import Stand

Array = npt.NDArray[np.float64]


def _frozen_array(name: str, value: npt.ArrayLike, shape: tuple[int, ...]) -> Array:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f'Dwell.{name} must be numeric with shape {shape}, got {value!r}') \
            from None
    if a.shape != shape:
        raise ValueError(f'Dwell.{name} must have shape {shape}, got {a.shape}')
    if not np.all(np.isfinite(a)):
        raise ValueError(f'Dwell.{name} must be finite, got {a.tolist()}')
    a.setflags(write=False)
    return a


def _finite(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'Dwell.{name} must be a number, got {value!r}') from None
    if not math.isfinite(v):
        raise ValueError(f'Dwell.{name} must be finite, got {value!r}')
    return v


@dataclass(frozen=True)
class Dwell:
    """
    One averaged table position.

    Attributes
    ----------
    face : int
        Face the block was mounted on (1 or 2).
    phi : float
        Mean table reading over the averaging interval, rad.
    y : (3,) ndarray
        Mean instrument output x, y, z at nominal device scale, m/s^2.
    cov : (3, 3) ndarray
        Covariance of that mean, (m/s^2)^2; symmetric positive definite.
    t_start, t_end : float
        Averaging interval, s (t_end >= t_start).
    phi_std : float
        Scatter of the table readings over the interval, rad (>= 0).
    n_samples : int
        Number of accelerometer windows averaged (>= 1).

    """

    face: int
    phi: float
    y: Array
    cov: Array
    t_start: float
    t_end: float
    phi_std: float = 0.0
    n_samples: int = 1

    def __post_init__(self) -> None:
        if isinstance(self.face, bool) or not isinstance(self.face, (int, np.integer)) \
                or self.face < 1:
            raise ValueError(f'Dwell.face must be a positive integer (1 or 2), '
                             f'got {self.face!r}')
        object.__setattr__(self, 'face', int(self.face))
        object.__setattr__(self, 'phi', _finite('phi', self.phi))
        object.__setattr__(self, 'y', _frozen_array('y', self.y, (3,)))
        cov = _frozen_array('cov', self.cov, (3, 3))
        asym = float(np.max(np.abs(cov - cov.T)))
        if asym > 1e-12 * max(float(np.max(np.abs(cov))), 1e-300):
            raise ValueError(f'Dwell.cov must be symmetric, got {cov.tolist()}')
        if np.min(np.linalg.eigvalsh(cov)) <= 0.0:
            raise ValueError(f'Dwell.cov must be positive definite, got {cov.tolist()}')
        object.__setattr__(self, 'cov', cov)
        t0, t1 = _finite('t_start', self.t_start), _finite('t_end', self.t_end)
        if t1 < t0:
            raise ValueError(f'Dwell.t_end ({t1!r}) must not precede t_start ({t0!r})')
        object.__setattr__(self, 't_start', t0)
        object.__setattr__(self, 't_end', t1)
        phi_std = _finite('phi_std', self.phi_std)
        if phi_std < 0:
            raise ValueError(f'Dwell.phi_std must be >= 0, got {phi_std!r}')
        object.__setattr__(self, 'phi_std', phi_std)
        if isinstance(self.n_samples, bool) or not isinstance(self.n_samples, (int, np.integer)) \
                or self.n_samples < 1:
            raise ValueError(f'Dwell.n_samples must be a positive integer, '
                             f'got {self.n_samples!r}')
        object.__setattr__(self, 'n_samples', int(self.n_samples))

    @property
    def t_mid(self) -> float:
        """Middle of the averaging interval, s."""
        return 0.5 * (self.t_start + self.t_end)


@dataclass
class RunData:
    """
    The dwells of one run plus the stand inputs.

    Attributes
    ----------
    dwells : list of Dwell
        In acquisition order.
    stand : Stand
        Known stand quantities (gamma, Delta, lambdas, G, optional chi).
    metadata : dict
        Free-form provenance (run id, plan, operator, ...), carried along untouched.

    """

    dwells: list[Dwell]
    stand: Stand
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.dwells = list(self.dwells)
        for i, d in enumerate(self.dwells):
            if not isinstance(d, Dwell):
                raise ValueError(f'RunData.dwells[{i}] must be a Dwell, got {type(d).__name__}')
        if not isinstance(self.stand, Stand):
            raise ValueError(f'RunData.stand must be a Stand, got {type(self.stand).__name__}')
        if not isinstance(self.metadata, dict):
            raise ValueError(f'RunData.metadata must be a dict, got '
                             f'{type(self.metadata).__name__}')

    def face(self, j: int) -> list[Dwell]:
        """Return the dwells of face ``j`` in acquisition order."""
        return [d for d in self.dwells if d.face == j]

    def face_indices(self, j: int) -> Array:
        """Return the positions in ``dwells`` of the dwells of face ``j``."""
        return np.array([i for i, d in enumerate(self.dwells) if d.face == j], dtype=int)

    @property
    def faces(self) -> tuple[int, ...]:
        """Face indices present in the dwells, sorted."""
        return tuple(sorted({d.face for d in self.dwells}))
