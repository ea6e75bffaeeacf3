"""
Stand geometry and forward model of the two-face method (docs/method.md §1-§2).

Internal units: accelerations in g0, scale errors dimensionless, angles rad, k in 1/g0.
The 24-parameter order and the blocks are `bacal_core.parameters`.

The module is a little over 500 lines because the forward model (eq. 1.1, 2.1), the exact
coefficient map 2.2 and its Jacobian share the same intermediate quantities and must change
together when a term is added; split, every model change would touch three files.
"""

from dataclasses import dataclass, field
import math
from typing import Mapping, Optional

import numpy as np
import numpy.typing as npt

from bacal_core.geometry import check_rotation, exp_so3, rot_x, rot_y, rot_z
from bacal_core.parameters import (BLOCKS, from_report, INDEX, N_PARAMETERS, PARAMETER_NAMES,
                                   to_report)
from bacal_core.units import ARCSEC, G0

Array = npt.NDArray[np.float64]

#: Columns of the cross-coupling block k_il: (i, l) for k_xy k_xz k_yx k_yz k_zx k_zy.
CROSS_PAIRS: tuple[tuple[int, int], ...] = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))
#: The other two axes of each channel, in CROSS_PAIRS order: k_il sits at [i, position of l].
_OTHER = np.array([[1, 2], [0, 2], [0, 1]])
#: Order of the degree-2 harmonic basis.
HARMONICS: tuple[str, ...] = ('1', 'sin phi', 'cos phi', 'sin 2phi', 'cos 2phi')


def _finite(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f'{name} must be finite, got {value!r}')
    return v


@dataclass(frozen=True)
class Stand:
    """
    Known stand quantities of one run (docs/method.md §1.3, §1.6, §4.2).

    Attributes
    ----------
    gamma : float
        Nominal angle between each face trace and the table axis, rad, in [0, pi/2].
    delta : float
        Attested inter-face error Delta (horizontal angle between the faces minus 2 gamma), rad.
    lambdas : tuple of float
        Levelling error lambda_j of face 3 about the axis, per face set-up j = 1, 2, rad.
    g_ratio : float
        Local gravity over g0, dimensionless, in (0.9, 1.1).
    chi_known : float or None
        Attested elevation of the table axis, rad, or None when it is to be estimated.

    """

    gamma: float = math.radians(45.0)
    delta: float = 0.0
    lambdas: tuple[float, ...] = (0.0, 0.0)
    g_ratio: float = 1.0
    chi_known: Optional[float] = None

    def __post_init__(self) -> None:
        gamma = _finite('gamma', self.gamma)
        if not 0.0 <= gamma <= math.pi / 2:
            raise ValueError(f'gamma must be in [0, pi/2] rad, got {gamma!r}')
        delta = _finite('delta', self.delta)
        if abs(delta) > math.radians(1.0):
            raise ValueError(f'delta must be within 1 deg (3600 arcsec), got {delta!r} rad')
        lambdas = tuple(_finite(f'lambdas[{i}]', v) for i, v in enumerate(self.lambdas))
        if len(lambdas) != 2:
            raise ValueError(f'lambdas must hold one level reading per face (2), '
                             f'got {len(lambdas)}: {self.lambdas!r}')
        if any(abs(v) > math.radians(1.0) for v in lambdas):
            raise ValueError(f'lambdas must be within 1 deg, got {lambdas!r} rad')
        g_ratio = _finite('g_ratio', self.g_ratio)
        if not 0.9 < g_ratio < 1.1:
            raise ValueError(f'g_ratio (g_local/g0) must be in (0.9, 1.1), got {g_ratio!r}')
        chi = self.chi_known
        if chi is not None:
            chi = _finite('chi_known', chi)
            if abs(chi) > math.radians(1.0):
                raise ValueError(f'chi_known must be within 1 deg, got {chi!r} rad')
        object.__setattr__(self, 'gamma', gamma)
        object.__setattr__(self, 'delta', delta)
        object.__setattr__(self, 'lambdas', lambdas)
        object.__setattr__(self, 'g_ratio', g_ratio)
        object.__setattr__(self, 'chi_known', chi)

    @classmethod
    def from_report(cls, *, gamma_deg: float, delta_arcsec: float,
                    level_arcsec: tuple[float, float], g_local_mps2: float,
                    chi_arcsec: Optional[float] = None) -> 'Stand':
        """Build a Stand from the stand parameters of docs/interface.md §2."""
        levels = tuple(level_arcsec)
        if len(levels) != 2:
            raise ValueError(f'level_arcsec must be [lambda_1, lambda_2], got {level_arcsec!r}')
        return cls(gamma=math.radians(_finite('gamma_deg', gamma_deg)),
                   delta=_finite('delta_arcsec', delta_arcsec) * ARCSEC,
                   lambdas=tuple(_finite(f'level_arcsec[{i}]', v) * ARCSEC
                                 for i, v in enumerate(levels)),
                   g_ratio=_finite('g_local_mps2', g_local_mps2) / G0,
                   chi_known=None if chi_arcsec is None
                   else _finite('chi_arcsec', chi_arcsec) * ARCSEC)

    @property
    def faces(self) -> tuple[int, ...]:
        """Face indices this stand models."""
        return tuple(range(1, len(self.lambdas) + 1))

    def check_face(self, face: int) -> int:
        """Return ``face`` if the stand models it, else raise ValueError naming it."""
        if isinstance(face, bool) or not isinstance(face, (int, np.integer)) \
                or int(face) not in self.faces:
            raise ValueError(f'face must be one of {self.faces}, got {face!r}')
        return int(face)

    def psi(self, face: int) -> float:
        """Return the azimuth psi_j of face j's trace from the axis, rad (+gamma, -(gamma+D))."""
        face = self.check_face(face)
        return self.gamma if face == 1 else -(self.gamma + self.delta)

    def level(self, face: int) -> float:
        """Return the levelling error lambda_j of face j, rad."""
        return self.lambdas[self.check_face(face) - 1]


@dataclass
class Parameters:
    """
    The 24 estimated parameters (internal units) and the nominal block orientation.

    Attributes
    ----------
    vector : (24,) ndarray
        Values in internal units, `PARAMETER_NAMES` order.
    R_n : (3, 3) ndarray
        Nominal block orientation C_{F1<-O} before Exp(e), a rotation matrix.

    """

    vector: Array
    R_n: Array = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        v = np.array(self.vector, dtype=float)
        if v.shape != (N_PARAMETERS,):
            raise ValueError(f'vector must have shape ({N_PARAMETERS},), got {v.shape}')
        bad = [PARAMETER_NAMES[i] for i in np.flatnonzero(~np.isfinite(v))]
        if bad:
            raise ValueError(f'vector must be finite; non-finite: {", ".join(bad)}')
        self.vector = v
        self.R_n = check_rotation('R_n', self.R_n)

    @classmethod
    def zeros(cls, R_n: Optional[npt.ArrayLike] = None) -> 'Parameters':
        """Return the nominal parameters (all zero) with R_n (identity when None)."""
        return cls(np.zeros(N_PARAMETERS), np.eye(3) if R_n is None else np.asarray(R_n))

    @classmethod
    def from_report(cls, mapping: Mapping[str, float],
                    R_n: Optional[npt.ArrayLike] = None) -> 'Parameters':
        """Build from name -> value in reporting units; every one of the 24 names is required."""
        missing = [n for n in PARAMETER_NAMES if n not in mapping]
        if missing:
            raise ValueError(f'mapping is missing parameters: {", ".join(missing)}')
        unknown = sorted(set(mapping) - set(PARAMETER_NAMES))
        if unknown:
            raise ValueError(f'mapping has unknown parameters: {", ".join(unknown)}')
        vector = np.array([from_report(n, float(mapping[n])) for n in PARAMETER_NAMES])
        return cls(vector, np.eye(3) if R_n is None else np.asarray(R_n))

    def report(self) -> dict[str, float]:
        """Return name -> value in reporting units."""
        return {n: float(to_report(n, self.vector[i])) for i, n in enumerate(PARAMETER_NAMES)}

    def get(self, name: str) -> float:
        """Return the value of ``name`` in internal units."""
        try:
            return float(self.vector[INDEX[name]])
        except KeyError:
            raise KeyError(f'unknown parameter {name!r}') from None

    def copy(self) -> 'Parameters':
        """Return an independent copy."""
        return Parameters(self.vector.copy(), self.R_n.copy())

    @property
    def b(self) -> Array:
        """Biases b_x, b_y, b_z, g0."""
        return self.vector[BLOCKS['b']]

    @property
    def m(self) -> Array:
        """Scale-factor errors m_x, m_y, m_z, dimensionless."""
        return self.vector[BLOCKS['m']]

    @property
    def eta(self) -> Array:
        """Non-orthogonality angles eta_xy, eta_xz, eta_yz, rad."""
        return self.vector[BLOCKS['eta']]

    @property
    def k(self) -> Array:
        """Nonlinearities k_x, k_y, k_z, 1/g0."""
        return self.vector[BLOCKS['k']]

    @property
    def k_cross(self) -> Array:
        """Cross-couplings k_xy, k_xz, k_yx, k_yz, k_zx, k_zy, 1/g0."""
        return self.vector[BLOCKS['k_cross']]

    @property
    def e(self) -> Array:
        """Small mounting rotation e_x, e_y, e_z after R_n, rad."""
        return self.vector[BLOCKS['e']]

    @property
    def beta(self) -> Array:
        """Face-2 inter-face errors in the vertical planes beta_x, beta_y, rad."""
        return self.vector[BLOCKS['beta']]

    @property
    def chi(self) -> float:
        """Elevation of the table axis, rad."""
        return float(self.vector[INDEX['chi']])

    @property
    def C_stand_block(self) -> Array:
        """C_{O<-O_k} = R_n Exp(e): block frame to stand (face-1 realised) frame."""
        return self.R_n @ exp_so3(self.e)


def _phi_array(phi: npt.ArrayLike) -> Array:
    a = np.atleast_1d(np.asarray(phi, dtype=float))
    if a.ndim != 1:
        raise ValueError(f'phi must be a scalar or a 1-D array, got shape {a.shape}')
    if not np.all(np.isfinite(a)):
        raise ValueError(f'phi must be finite, got {a.tolist()}')
    return a


def face_rotation(face: int, R_n: npt.ArrayLike, e: npt.ArrayLike,
                  beta: npt.ArrayLike) -> Array:
    """
    Return C_{Fj<-O}: R_n Exp(e) on face 1, Exp((beta_x, beta_y, 0)) R_n Exp(e) on face 2.

    Parameters
    ----------
    face : int
        1 or 2.
    R_n : (3, 3) array_like
        Nominal block orientation.
    e : (3,) or (P, 3) array_like
        Mounting rotation vector, rad.
    beta : (2,) or (P, 2) array_like
        Inter-face errors beta_x, beta_y, rad.

    Returns
    -------
    C : (3, 3) or (P, 3, 3) ndarray

    """
    c = np.einsum('ij,...jk->...ik', np.asarray(R_n, dtype=float), exp_so3(e))
    if face == 1:
        return c
    b = np.asarray(beta, dtype=float)
    b3 = np.concatenate([b, np.zeros(b.shape[:-1] + (1,))], axis=-1)
    return np.einsum('...ij,...jk->...ik', exp_so3(b3), c)


def platter_force(face: int, stand: Stand, chi: npt.ArrayLike) -> tuple[Array, Array, Array]:
    """
    Return a0^P, a_s^P, a_c^P of f^P(phi) = a0 + a_s sin(phi) + a_c cos(phi), g0 units.

    Parameters
    ----------
    face : int
        Face index (selects lambda_j).
    stand : Stand
    chi : float or (P,) array_like
        Axis elevation, rad.

    Returns
    -------
    a0, a_s, a_c : (3,) or (P, 3) ndarrays

    """
    lam = stand.level(face)
    c = np.asarray(chi, dtype=float)
    g = stand.g_ratio
    zero = np.zeros_like(c)
    gc = g * np.cos(c)
    a0 = np.stack([g * np.sin(c), zero, zero], axis=-1)
    a_s = np.stack([zero, gc * math.cos(lam), -gc * math.sin(lam)], axis=-1)
    a_c = np.stack([zero, gc * math.sin(lam), gc * math.cos(lam)], axis=-1)
    return a0, a_s, a_c


def specific_force_block(phi: npt.ArrayLike, face: int, stand: Stand, R_n: npt.ArrayLike,
                         e: npt.ArrayLike, beta: npt.ArrayLike, chi: float) -> Array:
    """
    Return the specific force in the block frame O, eq. (1.1).

    Parameters
    ----------
    phi : float or (N,) array_like
        Table readings, rad.
    face : int
        1 or 2.
    stand : Stand
    R_n : (3, 3) array_like
        Nominal block orientation C_{F1<-O}.
    e : (3,) array_like
        Mounting rotation vector, rad.
    beta : (2,) array_like
        Inter-face errors beta_x, beta_y, rad.
    chi : float
        Axis elevation, rad.

    Returns
    -------
    f_O : (N, 3) ndarray
        Specific force, g0 units.

    """
    face = stand.check_face(face)
    p = _phi_array(phi)
    R = check_rotation('R_n', R_n, tol=1e-6)
    f_h = np.array([0.0, 0.0, stand.g_ratio])
    f_b = rot_y(chi) @ f_h
    f_p = np.einsum('nji,j->ni', rot_x(p + stand.level(face)), f_b)
    k = face_rotation(face, R, e, beta).T @ rot_z(stand.psi(face)).T
    return f_p @ k.T


def block_output(f_O: npt.ArrayLike, params: Parameters) -> Array:
    """
    Return the block output y = b + M [u + n(u)], u = A f, eq. (2.1).

    Parameters
    ----------
    f_O : (N, 3) array_like
        Specific force in the block frame, g0 units.
    params : Parameters
        Uses b, m, eta, k, k_cross.

    Returns
    -------
    y : (N, 3) ndarray
        Output, g0 units.

    """
    f = np.atleast_2d(np.asarray(f_O, dtype=float))
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f'f_O must have shape (N, 3), got {np.shape(f_O)}')
    u = f @ model_matrix(params.eta).T
    n = u * u * params.k
    for col, (i, l) in enumerate(CROSS_PAIRS):
        n[:, i] += params.k_cross[col] * u[:, i] * u[:, l]
    return params.b + (1.0 + params.m) * (u + n)


def model_matrix(eta: npt.ArrayLike) -> Array:
    """
    Return A = I - H/2 with H the symmetric matrix of eta_xy, eta_xz, eta_yz.

    Parameters
    ----------
    eta : (3,) or (P, 3) array_like
        Non-orthogonality angles, rad.

    Returns
    -------
    A : (3, 3) or (P, 3, 3) ndarray

    """
    h = np.asarray(eta, dtype=float)
    a = np.broadcast_to(np.eye(3), h.shape[:-1] + (3, 3)).copy()
    for col, (i, l) in enumerate(((0, 1), (0, 2), (1, 2))):
        a[..., i, l] -= h[..., col] / 2.0
        a[..., l, i] -= h[..., col] / 2.0
    return a


def predict(phi: npt.ArrayLike, face: int, params: Parameters, stand: Stand) -> Array:
    """
    Return the predicted block output at table readings ``phi`` on ``face``.

    Parameters
    ----------
    phi : float or (N,) array_like
        Table readings, rad.
    face : int
    params : Parameters
    stand : Stand

    Returns
    -------
    y : (N, 3) ndarray
        Output, g0 units.

    """
    f = specific_force_block(phi, face, stand, params.R_n, params.e, params.beta, params.chi)
    return block_output(f, params)


def harmonic_basis(phi: npt.ArrayLike, degree: int = 2) -> Array:
    """
    Return the trigonometric basis 1, sin phi, cos phi, ..., sin(d phi), cos(d phi).

    Parameters
    ----------
    phi : float or (N,) array_like
        Angles, rad.
    degree : int
        Highest harmonic d (2 for the model of section 2.2; 3 for a K3 extension).

    Returns
    -------
    F : (N, 1 + 2 d) ndarray

    """
    if isinstance(degree, bool) or not isinstance(degree, int) or degree < 1:
        raise ValueError(f'degree must be a positive integer, got {degree!r}')
    p = _phi_array(phi)
    cols = [np.ones_like(p)]
    for n in range(1, degree + 1):
        cols += [np.sin(n * p), np.cos(n * p)]
    return np.stack(cols, axis=1)


def harmonic_basis_derivative(phi: npt.ArrayLike, degree: int = 2) -> Array:
    """Return d/dphi of `harmonic_basis` (same shape, per rad)."""
    if isinstance(degree, bool) or not isinstance(degree, int) or degree < 1:
        raise ValueError(f'degree must be a positive integer, got {degree!r}')
    p = _phi_array(phi)
    cols = [np.zeros_like(p)]
    for n in range(1, degree + 1):
        cols += [n * np.cos(n * p), -n * np.sin(n * p)]
    return np.stack(cols, axis=1)


def coefficients_batch(vectors: npt.ArrayLike, R_n: npt.ArrayLike, face: int,
                       stand: Stand) -> Array:
    """
    Return the exact generalized coefficients (2.2) for a stack of parameter vectors.

    Parameters
    ----------
    vectors : (P, 24) array_like
        Parameter vectors, internal units.
    R_n : (3, 3) array_like
        Nominal block orientation shared by the stack.
    face : int
    stand : Stand

    Returns
    -------
    c : (P, 3, 5) ndarray
        Rows x, y, z; columns 1, sin phi, cos phi, sin 2phi, cos 2phi; g0 units.

    """
    face = stand.check_face(face)
    v = np.asarray(vectors, dtype=float)
    if v.ndim != 2 or v.shape[1] != N_PARAMETERS:
        raise ValueError(f'vectors must have shape (P, {N_PARAMETERS}), got {v.shape}')
    b, m, eta, k, kc, e, beta = (v[:, BLOCKS[f]]
                                 for f in ('b', 'm', 'eta', 'k', 'k_cross', 'e', 'beta'))
    chi = v[:, INDEX['chi']]
    k_face = np.einsum('pji,jk->pik', face_rotation(face, R_n, e, beta),
                       rot_z(stand.psi(face)).T)
    a = model_matrix(eta)
    us = [np.einsum('pij,pjk,pk->pi', a, k_face, x) for x in platter_force(face, stand, chi)]
    u0, u_s, u_c = us

    kc2 = 0.5 * kc.reshape(-1, 3, 2)

    def q(x: Array, y: Array) -> Array:
        cross = x[:, :, None] * y[:, _OTHER] + x[:, _OTHER] * y[:, :, None]
        return k * x * y + np.sum(kc2 * cross, axis=2)

    qss, qcc = q(u_s, u_s), q(u_c, u_c)
    scale = 1.0 + m
    c = np.empty((v.shape[0], 3, 5))
    c[:, :, 0] = b + scale * (u0 + q(u0, u0) + 0.5 * (qss + qcc))
    c[:, :, 1] = scale * (u_s + 2.0 * q(u0, u_s))
    c[:, :, 2] = scale * (u_c + 2.0 * q(u0, u_c))
    c[:, :, 3] = scale * q(u_s, u_c)
    c[:, :, 4] = scale * 0.5 * (qcc - qss)
    return c


def generalized_coefficients(face: int, params: Parameters, stand: Stand) -> Array:
    """
    Return the exact generalized coefficients of ``face``, eq. (2.2).

    Returns
    -------
    c : (3, 5) ndarray
        Rows x, y, z; columns 1, sin phi, cos phi, sin 2phi, cos 2phi; g0 units, so that
        ``predict(phi, face, params, stand) == harmonic_basis(phi) @ c.T``.

    """
    return coefficients_batch(params.vector[None, :], params.R_n, face, stand)[0]


#: Central-difference step of `coefficient_jacobian`, internal units.
JACOBIAN_STEP = 1e-7


def coefficient_jacobian(face: int, params: Parameters, stand: Stand,
                         step: float = JACOBIAN_STEP) -> Array:
    """
    Return d c / d p of the exact map (2.2) by vectorised central differences.

    Parameters
    ----------
    face : int
    params : Parameters
        Linearization point (e is perturbed about its value, after R_n).
    stand : Stand
    step : float
        Step in internal units for every parameter.

    Returns
    -------
    J : (15, 24) ndarray
        Rows channel-major (x: 1, s, c, s2, c2; then y; then z), g0 per internal unit.

    """
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f'step must be positive and finite, got {step!r}')
    eye = np.eye(N_PARAMETERS) * step
    stack = np.concatenate([params.vector + eye, params.vector - eye])
    c = coefficients_batch(stack, params.R_n, face, stand).reshape(2, N_PARAMETERS, 15)
    return ((c[0] - c[1]) / (2.0 * step)).T
