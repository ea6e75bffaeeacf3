"""INS-side compensation (docs/method.md §8.1-§8.2): raw block outputs to stand- or G-frame force.

Per sample, with the calibrated intrinsic parameters of block k:

    u = (y - b) / (1 + m),   u <- (y - b) / (1 + m) - n(u)   (fixed-point passes),
    f^{O_k} = A⁻¹ u,   f^O = C_k f^{O_k},   f^G = C_{G<-O} f^O.

The forward model (A, n) is evaluated through ``model.block_output`` so that the inverse here and
the model the estimator fits are one definition.
"""

from dataclasses import dataclass, field

import numpy as np

from bacal_core.geometry import check_rotation, log_so3
from bacal_core.model import block_output, model_matrix, Parameters
from bacal_core.parameters import INTRINSIC
from bacal_core.units import ARCSEC, G0

DEFAULT_PASSES = 3
#: Largest accepted max |C Cᵀ − I| of the alignments given (1e-8 rad ≈ 0.002″).
ROTATION_TOL = 1e-8


@dataclass
class Compensator:
    """Apply a block calibration to raw outputs.

    Parameters
    ----------
    params : Parameters
        Intrinsic parameters b, m, η, k, k_il in internal units (mounting parts are ignored).
    C_stand_block : numpy.ndarray, shape (3, 3)
        C_k = C_{O<-O_k} from the calibration.
    C_G_O : numpy.ndarray, shape (3, 3), optional
        C_{G<-O}, the factory stand-to-gyro-unit alignment; identity if not given.
    passes : int
        Fixed-point passes for n(u) (error O(k²a³) ≈ 1e-10 g after 2-3 passes).
    """

    params: Parameters
    C_stand_block: np.ndarray
    C_G_O: np.ndarray | None = None
    passes: int = DEFAULT_PASSES
    A: np.ndarray = field(init=False)
    A_inv: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        if not isinstance(self.passes, int) or self.passes < 1:
            raise ValueError(f'passes: expected an integer >= 1, got {self.passes!r}')
        self.C_stand_block = check_rotation('C_stand_block', self.C_stand_block, ROTATION_TOL)
        self.C_G_O = np.eye(3) if self.C_G_O is None \
            else check_rotation('C_G_O', self.C_G_O, ROTATION_TOL)
        self.A = model_matrix(self.params.eta)
        self.A_inv = np.linalg.inv(self.A)
        self._intrinsic = Parameters.zeros()
        self._intrinsic.vector[INTRINSIC] = self.params.vector[INTRINSIC]

    @property
    def T(self) -> np.ndarray:
        """Return T_k = C_{G<-O} C_k A⁻¹, the linear part the INS applies to u, (3, 3)."""
        assert self.C_G_O is not None
        return self.C_G_O @ self.C_stand_block @ self.A_inv

    def u_from_output(self, y_g: np.ndarray) -> np.ndarray:
        """Return u = A f from outputs in g0 units, (N, 3), by fixed-point passes for n(u)."""
        b = self.params.b
        scale = 1.0 + self.params.m
        u0 = (y_g - b) / scale
        u = u0.copy()
        for _ in range(self.passes):
            # n(u) of the model: (block_output(A⁻¹u) - b) / (1 + m) - u.
            n_u = (block_output(u @ self.A_inv.T, self._intrinsic) - b) / scale - u
            u = u0 - n_u
        return u

    def _check(self, y_mps2: np.ndarray) -> tuple[np.ndarray, bool]:
        y = np.asarray(y_mps2, dtype=float)
        single = y.ndim == 1
        y2 = y.reshape(1, -1) if single else y
        if y2.ndim != 2 or y2.shape[1] != 3:
            raise ValueError(f'y_mps2: expected shape (3,) or (N, 3), got {y.shape}')
        if not np.all(np.isfinite(y2)):
            raise ValueError('y_mps2: non-finite raw output')
        return y2, single

    def block_frame(self, y_mps2: np.ndarray) -> np.ndarray:
        """Return f^{O_k} in m/s² from raw outputs y in m/s², shape (3,) or (N, 3)."""
        y, single = self._check(y_mps2)
        f = self.u_from_output(y / G0) @ self.A_inv.T * G0
        return f[0] if single else f

    def stand_frame(self, y_mps2: np.ndarray) -> np.ndarray:
        """Return f^O = C_k f^{O_k} in m/s², shape as ``y_mps2``."""
        return self.block_frame(y_mps2) @ self.C_stand_block.T

    def g_frame(self, y_mps2: np.ndarray) -> np.ndarray:
        """Return f^G = C_{G<-O} C_k f^{O_k} in m/s², shape as ``y_mps2``."""
        assert self.C_G_O is not None
        return self.stand_frame(y_mps2) @ self.C_G_O.T


def factory_alignment(C_hat_G_Ok0: np.ndarray, C_k0: np.ndarray) -> np.ndarray:
    """Return C_{G<-O} = Ĉ_{G<-O_k0} C_k0ᵀ (docs/method.md §8.1) from a master block k0, (3, 3)."""
    return (check_rotation('C_hat_G_Ok0', C_hat_G_Ok0, ROTATION_TOL)
            @ check_rotation('C_k0', C_k0, ROTATION_TOL).T)


def interchangeability_error_arcsec(C_hat_G_Ok: np.ndarray, C_G_O: np.ndarray,
                                    C_k: np.ndarray) -> float:
    """Return the angle between Ĉ_{G<-O_k} measured in the INS and C_{G<-O} C_k, in arcsec.

    docs/method.md §8.2: after replacing a block it should stay within 1-2″.
    """
    D = (check_rotation('C_hat_G_Ok', C_hat_G_Ok, ROTATION_TOL).T
         @ check_rotation('C_G_O', C_G_O, ROTATION_TOL) @ check_rotation('C_k', C_k, ROTATION_TOL))
    return float(np.linalg.norm(log_so3(D)) / ARCSEC)
