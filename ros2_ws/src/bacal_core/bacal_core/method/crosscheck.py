"""
The single-step Levenberg-Marquardt cross-check of the two-step estimator (docs/method.md §4.7).

`estimate_lm` minimises the same weighted residuals of the raw averaged outputs as
`solver.estimate`, over all unknowns at once, so that the two must agree to a small fraction of
σ (§6.5). It shares the problem (`problem.RunModel`) and the start, re-basing and result
assembly of the two-step solver.
"""

from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares, OptimizeResult

from bacal_core.method.problem import RunModel
from bacal_core.method.solver import (apply_step, Estimate, EstimatorOptions, finish,
                                      prepare, rebase, starting_point, step_a)
from bacal_core.model import Parameters
from bacal_core.parameters import N_PARAMETERS
from bacal_core.run.dwell import RunData
from bacal_core.units import ARCSEC

Array = npt.NDArray[np.float64]

#: Largest max |moved| / σ of a pass that counts as "the solution stopped moving".
SETTLED_STEP_OVER_SIGMA = 1e-6


@dataclass
class _Problem:
    """The whitened least-squares problem about a fixed start (steps in reporting units)."""

    model: RunModel
    free: Array
    start: Parameters
    y_ug: Array

    @property
    def n_free(self) -> int:
        return int(np.sum(self.free))

    def unpack(self, x: Array) -> tuple[Parameters, Array]:
        """Return parameters and extensions at step ``x`` from the start."""
        return apply_step(self.start, np.zeros(self.model.n - N_PARAMETERS), x, self.model,
                          self.free)

    def whitening(self, params: Parameters, sigma_phi: float) -> Array:
        """Return L_k^-1 with L_k L_k^T = R_k at ``params``, (N, 3, 3), 1/ug."""
        out = np.zeros((self.y_ug.shape[0], 3, 3))
        for j in self.model.faces:
            L = np.linalg.cholesky(self.model.noise(j, params, sigma_phi))
            out[self.model.index[j]] = np.linalg.inv(L)
        return out

    def residual(self, x: Array, white: Array) -> Array:
        """Return the whitened residuals L^-1 (y - h) at ``x``, (3 N,)."""
        p, e = self.unpack(x)
        return np.einsum('kab,kb->ka', white, self.y_ug - self.model.predict_direct(p, e)).ravel()

    def jacobian(self, x: Array, white: Array) -> Array:
        """Return d residual / d x at ``x``, (3 N, n_free)."""
        p, _ = self.unpack(x)
        out = np.zeros((self.y_ug.shape[0], 3, self.n_free))
        for j in self.model.faces:
            idx = self.model.index[j]
            Jc = self.model.jacobian(j, p)[:, self.free]
            out[idx] = -np.einsum('kab,kbi,in->kan', white[idx], self.model.H[j], Jc)
        return out.reshape(-1, self.n_free)


def _observed_ug(model: RunModel, n_dwell: int) -> Array:
    y = np.zeros((n_dwell, 3))
    for j in model.faces:
        y[model.index[j]] = model.y_ug[j]
    return y


def _solve_pass(problem: _Problem, x: Array, white: Array, tol: float) -> OptimizeResult:
    return least_squares(problem.residual, x, jac=problem.jacobian, args=(white,), method='lm',
                         xtol=tol, ftol=tol, gtol=tol, max_nfev=200 * (problem.n_free + 1))


def _pass_record(npass: int, sol: OptimizeResult, moved: Array) -> dict[str, Any]:
    cov = np.linalg.pinv(sol.jac.T @ sol.jac)
    return {'iteration': npass,
            'max_step_over_sigma': float(np.max(moved / np.sqrt(np.diag(cov)))),
            'chi2': float(2.0 * sol.cost), 'nfev': int(sol.nfev), 'status': int(sol.status)}


def estimate_lm(run: RunData, options: Optional[EstimatorOptions] = None,
                tol: float = 1e-14, max_passes: int = 4) -> Estimate:
    """
    Estimate by single-step Levenberg-Marquardt on the raw averaged data (section 4.7).

    Minimises sum_k r_k^T R_k^-1 r_k over the unknowns in reporting units (scipy
    ``least_squares(method='lm')`` on whitened residuals of eqs. (1.1)+(2.1)). R_k carries the
    table-angle term evaluated at the current solution, so it is refreshed in up to
    ``max_passes`` outer passes until the solution stops moving.

    Parameters
    ----------
    run : RunData
    options : EstimatorOptions, optional
        initializer, sigma_phi_arcsec, drift, chi_mode and R_n are used.
    tol : float
        xtol, ftol and gtol of the LM solver.
    max_passes : int
        Outer passes refreshing R_k.

    Returns
    -------
    Estimate
        ``iterations`` holds one entry per pass (function evaluations as 'nfev').

    """
    options = options or EstimatorOptions()
    model, free = prepare(run, options)
    start = rebase(starting_point(model, options, options.initializer))
    sigma_phi = options.sigma_phi_arcsec * ARCSEC
    problem = _Problem(model, free, start, _observed_ug(model, len(run.dwells)))
    params, ext = start, np.zeros(model.n - N_PARAMETERS)
    x = np.zeros(problem.n_free)
    iterations: list[dict[str, Any]] = []
    converged = False
    for npass in range(1, max_passes + 1):
        sol = _solve_pass(problem, x, problem.whitening(params, sigma_phi), tol)
        iterations.append(_pass_record(npass, sol, np.abs(sol.x - x)))
        x = sol.x
        params, ext = problem.unpack(x)
        if npass > 1 and iterations[-1]['max_step_over_sigma'] < SETTLED_STEP_OVER_SIGMA:
            converged = sol.status > 0
            break
    params = rebase(params)
    fits, coeffs, _ = step_a(model, params, ext, sigma_phi, 'information')
    return finish(model, options, params, ext, free, iterations, converged, fits, coeffs, 'lm',
                  options.initializer, False)
