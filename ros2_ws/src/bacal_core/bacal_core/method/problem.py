"""The estimation problem of one run (docs/method.md §4.1-§4.4), shared by both estimators.

`RunModel` holds, for a fixed set of unknowns (the 24 parameters and any extensions), the
per-face data of a run and everything the two-step iteration (`solver`) and the LM cross-check
(`crosscheck`) evaluate there: the generalized coefficients with drift and bias-jump terms, their
Jacobian, the dwell noise R_k with the table-angle term, and the direct prediction of
eqs. (1.1)+(2.1).
"""

import numpy as np
import numpy.typing as npt

from bacal_core.method import kalman
from bacal_core.model import (coefficient_jacobian, coefficients_batch,
                              harmonic_basis_derivative, Parameters, predict, Stand)
from bacal_core.parameters import DRIFT_NAMES, jump_names, N_PARAMETERS, report_scale_vector
from bacal_core.run.dwell import RunData
from bacal_core.units import G0, HOUR, UG

Array = npt.NDArray[np.float64]

#: Harmonic degree of the exact model (section 2.2).
DEGREE = 2


class RunModel:
    """
    Indexing and prediction of one run for a fixed set of unknowns.

    Parameters
    ----------
    run : RunData
    stand : Stand
        The stand the prediction uses (the run's, or a perturbed one for consider terms).
    names : list of str
        The unknowns: `PARAMETER_NAMES` followed by the enabled extensions.
    t_ref : float
        Reference time of the drift terms, s.

    """

    def __init__(self, run: RunData, stand: Stand, names: list[str], t_ref: float) -> None:
        self.run = run
        self.stand = stand
        self.names = names
        self.n = len(names)
        self.scale = report_scale_vector(names)
        self.t_ref = t_ref
        self.drift = [names.index(n) for n in DRIFT_NAMES] if DRIFT_NAMES[0] in names else []
        jn = jump_names(2)
        self.jumps = [names.index(n) for n in jn] if jn[0] in names else []
        self.faces = stand.faces
        self.index = {j: run.face_indices(j) for j in self.faces}
        dwells = run.dwells
        self.phi = {j: np.array([dwells[i].phi for i in self.index[j]]) for j in self.faces}
        self.t = {j: np.array([dwells[i].t_mid for i in self.index[j]]) for j in self.faces}
        self.t_face = {j: float(np.mean(self.t[j])) for j in self.faces}
        self.y_ug = {j: np.array([dwells[i].y for i in self.index[j]]) / (G0 * UG)
                     for j in self.faces}
        self.cov_ug = {j: np.array([dwells[i].cov for i in self.index[j]]) / (G0 * UG) ** 2
                       for j in self.faces}
        self.H = {j: kalman.face_design(self.phi[j], self.t[j] if self.drift else None,
                                        self.t_face[j], DEGREE) for j in self.faces}
        self.dF = {j: harmonic_basis_derivative(self.phi[j], DEGREE) for j in self.faces}
        self._last: dict[int, tuple[tuple[int, bytes, bytes], Array]] = {}

    def base_coefficients(self, j: int, params: Parameters) -> Array:
        """Return the (3, 5) coefficients of face j, ug, remembering the last point per face."""
        key = (j, params.vector.tobytes(), params.R_n.tobytes())
        cached = self._last.get(j)
        if cached is not None and cached[0] == key:
            return cached[1]
        c = coefficients_batch(params.vector[None, :], params.R_n, j, self.stand)[0] / UG
        c.setflags(write=False)
        self._last[j] = (key, c)
        return c

    def coefficients(self, j: int, params: Parameters, ext: Array) -> Array:
        """Return the extended coefficient vector of face j, ug (drift slopes ug/h)."""
        return self._extend(j, self.base_coefficients(j, params).ravel(), ext)

    def _extend(self, j: int, c15: Array, ext: Array) -> Array:
        c = c15.copy()
        nb = 2 * DEGREE + 1
        const = [0, nb, 2 * nb]
        if self.drift:
            d = ext[[i - N_PARAMETERS for i in self.drift]] / UG  # ug/s
            c[const] += d * (self.t_face[j] - self.t_ref)
            c = np.concatenate([c, d * HOUR])
        if self.jumps and j == 2:
            c[const] += ext[[i - N_PARAMETERS for i in self.jumps]] / UG
        return c

    def jacobian(self, j: int, params: Parameters) -> Array:
        """Return d c_j / d unknowns, ug (or ug/h) per reporting unit, (15 [+3], n)."""
        base = coefficient_jacobian(j, params, self.stand) / UG * self.scale[:N_PARAMETERS]
        nb = 2 * DEGREE + 1
        rows = base.shape[0] + (3 if self.drift else 0)
        J = np.zeros((rows, self.n))
        J[:base.shape[0], :N_PARAMETERS] = base
        for ch, col in enumerate(self.drift):
            J[ch * nb, col] = (self.t_face[j] - self.t_ref) / HOUR
            J[3 * nb + ch, col] = 1.0
        if j == 2:
            for ch, col in enumerate(self.jumps):
                J[ch * nb, col] = 1.0
        return J

    def noise(self, j: int, params: Parameters, sigma_phi: float) -> Array:
        """Return R_k = cov_k + sigma_phi^2 dy/dphi dy/dphi^T per dwell of face j, ug^2."""
        dy = self.dF[j] @ self.base_coefficients(j, params).T
        return self.cov_ug[j] + sigma_phi ** 2 * np.einsum('ka,kb->kab', dy, dy)

    def predict_direct(self, params: Parameters, ext: Array) -> Array:
        """Return h per dwell from eqs. (1.1)+(2.1) plus extensions, ug, run.dwells order."""
        out = np.zeros((len(self.run.dwells), 3))
        for j in self.faces:
            h = predict(self.phi[j], j, params, self.stand) / UG
            if self.drift:
                d = ext[[i - N_PARAMETERS for i in self.drift]] / UG
                h = h + np.outer(self.t[j] - self.t_ref, d)
            if self.jumps and j == 2:
                h = h + ext[[i - N_PARAMETERS for i in self.jumps]] / UG
            out[self.index[j]] = h
        return out
