"""Rotations (docs/method.md §1.1): elementary matrices, SO(3) exp/log, polar split, checks."""

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]

#: Default largest accepted max |R Rᵀ − I| of `check_rotation` (numerically orthonormal).
ROTATION_TOL = 1e-9


def check_rotation(name: str, R: npt.ArrayLike, tol: float = ROTATION_TOL) -> Array:
    """
    Return ``R`` as a new array if it is a rotation matrix, else raise ValueError naming it.

    Parameters
    ----------
    name : str
        What ``R`` is, for the message.
    R : (3, 3) array_like
    tol : float
        Largest accepted max |R Rᵀ − I|.

    Returns
    -------
    R : (3, 3) ndarray
        A copy of the input.

    """
    m = np.array(R, dtype=float)
    if m.shape != (3, 3):
        raise ValueError(f'{name} must have shape (3, 3), got {m.shape}')
    if not np.all(np.isfinite(m)):
        raise ValueError(f'{name} must be finite, got {m.tolist()}')
    err = float(np.max(np.abs(m @ m.T - np.eye(3))))
    if err > tol:
        raise ValueError(f'{name} must be a rotation matrix: not orthonormal, max |R R^T - I| '
                         f'= {err:.3g} > {tol:g}')
    det = float(np.linalg.det(m))
    if det < 0:
        raise ValueError(f'{name} must be a rotation matrix: a reflection, det = {det:.6f}')
    return m


def _elementary(alpha: npt.ArrayLike, axis: int) -> Array:
    a = np.asarray(alpha, dtype=float)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def rot_x(alpha: npt.ArrayLike) -> Array:
    """
    Return R_x(alpha), the DCM C_{A<-B} of a frame B turned by alpha about A's x axis.

    Parameters
    ----------
    alpha : float or (...,) array_like
        Angle, rad.

    Returns
    -------
    R : (3, 3) or (..., 3, 3) ndarray

    """
    return _elementary(alpha, 0)


def rot_y(alpha: npt.ArrayLike) -> Array:
    """Return R_y(alpha) (see `rot_x`); alpha in rad, shape (...,) gives (..., 3, 3)."""
    return _elementary(alpha, 1)


def rot_z(alpha: npt.ArrayLike) -> Array:
    """Return R_z(alpha) (see `rot_x`); alpha in rad, shape (...,) gives (..., 3, 3)."""
    return _elementary(alpha, 2)


def skew(v: npt.ArrayLike) -> Array:
    """
    Return the cross-product matrix [v x] (its product with w is the cross product).

    Parameters
    ----------
    v : (3,) or (..., 3) array_like

    Returns
    -------
    S : (3, 3) or (..., 3, 3) ndarray

    """
    a = np.asarray(v, dtype=float)
    if a.shape[-1:] != (3,):
        raise ValueError(f'v must have a last dimension of 3, got shape {a.shape}')
    out = np.zeros(a.shape + (3,))
    out[..., 0, 1] = -a[..., 2]
    out[..., 0, 2] = a[..., 1]
    out[..., 1, 0] = a[..., 2]
    out[..., 1, 2] = -a[..., 0]
    out[..., 2, 0] = -a[..., 1]
    out[..., 2, 1] = a[..., 0]
    return out


def exp_so3(theta: npt.ArrayLike) -> Array:
    """
    Return Exp(theta) = I + sin|t|/|t| [t x] + (1 - cos|t|)/|t|^2 [t x]^2.

    Parameters
    ----------
    theta : (3,) or (..., 3) array_like
        Rotation vector, rad.

    Returns
    -------
    R : (3, 3) or (..., 3, 3) ndarray
        Rotation matrix; exact for any angle, Taylor series below 1e-4 rad.

    """
    t = np.asarray(theta, dtype=float)
    if t.shape[-1:] != (3,):
        raise ValueError(f'theta must have a last dimension of 3, got shape {t.shape}')
    angle2 = np.sum(t * t, axis=-1)
    angle = np.sqrt(angle2)
    small = angle < 1e-4
    safe = np.where(small, 1.0, angle)
    a = np.where(small, 1.0 - angle2 / 6.0 + angle2 ** 2 / 120.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - angle2 / 24.0 + angle2 ** 2 / 720.0,
                 (1.0 - np.cos(safe)) / (safe * safe))
    k = skew(t)
    return (np.eye(3) + a[..., None, None] * k
            + b[..., None, None] * np.einsum('...ij,...jk->...ik', k, k))


def log_so3(R: npt.ArrayLike) -> Array:
    """
    Return the rotation vector theta with Exp(theta) = R.

    Parameters
    ----------
    R : (3, 3) array_like
        Rotation matrix (orthonormal, det +1 within 1e-6).

    Returns
    -------
    theta : (3,) ndarray
        Rotation vector, rad, |theta| <= pi.

    """
    m = check_rotation('R', R, tol=1e-6)
    cos = np.clip((np.trace(m) - 1.0) / 2.0, -1.0, 1.0)
    angle = float(np.arccos(cos))
    w = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    if angle < 1e-4:
        return w / 2.0 * (1.0 + angle * angle / 6.0)
    if angle < np.pi - 1e-4:
        return w * angle / (2.0 * np.sin(angle))
    # Near pi: axis from the symmetric part, sign from the antisymmetric part.
    sym = (m + m.T) / 2.0 - cos * np.eye(3)
    axis = sym[int(np.argmax(np.diag(sym)))]
    axis = axis / np.linalg.norm(axis)
    if np.dot(axis, w) < 0:
        axis = -axis
    return axis * angle


def polar(G: npt.ArrayLike) -> tuple[Array, Array]:
    """
    Split G = P U into a symmetric positive definite P and a rotation U (left polar form).

    Parameters
    ----------
    G : (3, 3) array_like
        Non-singular matrix with det G > 0.

    Returns
    -------
    P : (3, 3) ndarray
        Symmetric positive definite factor.
    U : (3, 3) ndarray
        Rotation matrix (det +1).

    """
    m = np.asarray(G, dtype=float)
    if m.shape != (3, 3):
        raise ValueError(f'G must have shape (3, 3), got {m.shape}')
    if not np.all(np.isfinite(m)):
        raise ValueError(f'G must be finite, got {m.tolist()}')
    w, s, vt = np.linalg.svd(m)
    if s[-1] <= 1e-12 * s[0]:
        raise ValueError(f'G is singular (singular values {s.tolist()})')
    u = w @ vt
    if np.linalg.det(u) < 0:
        raise ValueError(f'G has det {np.linalg.det(m):.6g} < 0: a reflection, not a rotation')
    p = w @ np.diag(s) @ w.T
    return (p + p.T) / 2.0, u
