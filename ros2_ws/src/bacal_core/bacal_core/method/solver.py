"""
The two-step iterative estimator (docs/method.md §4.3-§4.6).

Step (a) fits, per face, corrections to the generalized coefficients with a linear Kalman
filter (`bacal_core.method.kalman`); step (b) solves the weighted linear system over both faces
with the Jacobian of the exact coefficient map (2.2); the mounting rotation is re-based after
every step. The problem of one run (unknowns, prediction, noise) is `problem.RunModel`; the
single-step LM cross-check (section 4.7) is `crosscheck.estimate_lm`, built from the steps here
(`prepare`, `starting_point`, `rebase`, `apply_step`, `step_a`, `finish`).

Unknowns are the 24 parameters of `PARAMETER_NAMES`, plus, when enabled, a per-channel linear
drift d_x, d_y, d_z (continuous over both faces, ug/h, reference time = mean dwell time) and,
with ``chi_mode='fixed'``, the face-2 bias jumps jump2_b_x, jump2_b_y, jump2_b_z (ug); then chi
is held at ``stand.chi_known`` (docs/method.md §3.1: with chi known all three jumps are
identifiable).

`EstimatorOptions()` holds the production defaults: the estimator node, replay, the pipeline
and the Monte Carlo acceptance all run with them (the stand parameter table reads them).

The module is somewhat over 500 lines because the option and input checks, both initializers,
the plausibility test that chooses between them and the guarded normal-equation solve belong to
this one iteration and are used nowhere else.
"""

from dataclasses import dataclass, field
import math
from typing import Any, Optional

import numpy as np
import numpy.typing as npt

from bacal_core.geometry import check_rotation, exp_so3, log_so3, polar, rot_x, rot_y, rot_z
from bacal_core.method import kalman
from bacal_core.method.problem import DEGREE, RunModel
from bacal_core.model import Parameters, Stand
from bacal_core.parameters import (BLOCKS, DRIFT_NAMES, FAMILY, INDEX, jump_names,
                                   N_PARAMETERS, PARAMETER_NAMES)
from bacal_core.run.dwell import RunData
from bacal_core.units import ARCSEC, UG

Array = npt.NDArray[np.float64]

INITIALIZERS = ('nominal', 'polar')
CHI_MODES = ('estimate', 'fixed')
#: Fewest distinct table angles per face: a degree-2 trigonometric polynomial has 5 terms.
MIN_DISTINCT_ANGLES = 2 * DEGREE + 1
#: Angles closer than this are the same position when counting distinct angles, rad (0.2").
DISTINCT_ANGLE_TOL = 1e-6
#: Relative eigenvalue below which the normal matrix of step (b) is singular.
SINGULAR_RTOL = 1e-10
#: Column norm, relative to the largest, below which a column of the information is zero.
ZERO_COLUMN_RTOL = 1e-12
#: Largest |value| of a physical block per family, reporting units (ppm, μg/g²): ten times the
#: raw-block sizes the method is built for (docs/method.md §2.3: 10⁻³ scale errors, k of tens to
#: hundreds of μg/g²). A gain 1 + m ≤ 0 (m ≤ −10⁶ ppm) is the mirror solution: the same fit with
#: the gains of two axes negated and the mounting rotation turned by 180° about the third.
PLAUSIBLE_LIMITS: dict[str, float] = {'m': 1e4, 'k': 1e4, 'k_cross': 1e4}
_E = BLOCKS['e']


class EstimationError(ValueError):
    """The run cannot be estimated; the message names the problem."""


@dataclass
class EstimatorOptions:
    """
    Options of `estimate` and `crosscheck.estimate_lm`; the defaults are production's.

    Attributes
    ----------
    initializer : {'nominal', 'polar'}
        Option 0 (all zero, R_n) or option 1 (linear fit and polar decomposition, section 4.3).
    max_iterations : int
        Cap on two-step iterations (>= 1).
    step_tol : float
        Stop when max |dp_i| / sigma_i is below this ...
    chi2_rel_tol : float
        ... and the chi^2 change is below this times max(chi^2, 1).
    sigma_phi_arcsec : float
        1-sigma table-angle error entering R_k (section 4.4), arcsec.
    drift : bool
        Estimate a per-channel linear drift continuous over both faces.
    chi_mode : {'estimate', 'fixed'}
        'fixed' holds chi at stand.chi_known and estimates the face-2 bias jumps.
    kalman : {'filterpy', 'information'}
        Step (a) implementation.
    R_n : (3, 3) array_like or None
        Nominal block orientation C_{F1<-O}; identity when None. Reported e is relative to it.
    fallback : bool
        On divergence (chi^2 up twice in a row) or an implausible solution (`implausible`, the
        mirror solution of a mounting near 180° from the nominal start) restart once from the
        polar initializer.

    """

    initializer: str = 'polar'
    max_iterations: int = 10
    step_tol: float = 1e-3
    chi2_rel_tol: float = 1e-6
    sigma_phi_arcsec: float = 0.2
    drift: bool = False
    chi_mode: str = 'estimate'
    kalman: str = 'information'
    R_n: Optional[Any] = None
    fallback: bool = True


@dataclass
class Estimate:
    """
    Result of `estimate` or `crosscheck.estimate_lm`.

    Attributes
    ----------
    names : list of str
        The 24 parameter names followed by the enabled extensions.
    value : (n,) ndarray
        Estimates in reporting units; e_* is the rotation vector of C_stand_block relative to
        the options' nominal R_n.
    covariance : (n, n) ndarray
        Noise-only covariance, reporting units; for e_* it refers to a right perturbation of
        C_stand_block (C = C_hat Exp(de)). Rows of held parameters (chi when fixed) are zero.
    sigma : (n,) ndarray
        Square root of the covariance diagonal.
    C_stand_block : (3, 3) ndarray
        C_{O<-O_k}, block to stand (face-1 realised) frame.
    params : Parameters
        Final parameters, internal units, re-based: R_n == C_stand_block and e == 0.
    iterations : list of dict
        Per iteration: iteration, max_step_over_sigma, chi2 (after the step).
    converged : bool
    chi2 : float
        Sum over dwells of r^T R^-1 r at the solution.
    dof : int
        3 N_dwell minus the number of free unknowns.
    residuals_ug : (N, 3) ndarray
        y - h per dwell (run.dwells order), ug.
    face_coefficients : dict int -> (15,) or (18,) ndarray
        Generalized coefficients (ug; drift slopes ug/h) of the last step (a).
    face_information : dict int -> (15, 15) or (18, 18) ndarray
        Their information matrices, 1/ug^2.
    jacobian : (3 N, n) ndarray
        d h / d parameters in ug per reporting unit at the solution, dwell-major rows (x, y, z);
        held parameters (chi when fixed) keep their column, for consider terms.
    noise_weights : (N, 3, 3) ndarray
        Per-dwell R_k^-1 at the solution, 1/ug^2.
    free : (n,) ndarray of bool
        Which unknowns were estimated (False for chi when fixed).
    t_ref : float
        Reference time of the drift terms, s.
    method : str
        'two-step' or 'lm'.
    initializer : str
        The initializer that produced the result ('polar' after a fallback restart).
    restarted : bool
        Whether the fallback restarted the iteration.
    restart_reason : str
        Why it did ('diverged' or the `implausible` findings), '' when it did not.

    """

    names: list[str]
    value: Array
    covariance: Array
    sigma: Array
    C_stand_block: Array
    params: Parameters
    iterations: list[dict[str, Any]]
    converged: bool
    chi2: float
    dof: int
    residuals_ug: Array
    face_coefficients: dict[int, Array]
    face_information: dict[int, Array]
    jacobian: Array
    noise_weights: Array
    free: Array
    t_ref: float
    method: str
    initializer: str
    restarted: bool = False
    restart_reason: str = ''
    extensions: Array = field(default_factory=lambda: np.zeros(0))

    def get(self, name: str) -> float:
        """Return the value of ``name`` in reporting units."""
        try:
            return float(self.value[self.names.index(name)])
        except ValueError:
            raise KeyError(f'unknown parameter {name!r}; known: {", ".join(self.names)}') \
                from None

    def report(self) -> dict[str, tuple[float, float]]:
        """Return name -> (value, sigma) in reporting units."""
        return {n: (float(v), float(s)) for n, v, s in zip(self.names, self.value, self.sigma)}

    def predict_ug(self, run: RunData, stand: Optional[Stand] = None) -> Array:
        """
        Return h at the solution for the dwells of ``run``, ug, optionally with another stand.

        Useful for consider terms: finite differences of the prediction in lambda, Delta, G.

        Returns
        -------
        h : (N, 3) ndarray

        """
        model = RunModel(run, stand or run.stand, self.names, self.t_ref)
        return model.predict_direct(self.params, self.extensions)


def implausible(names: list[str], value: npt.ArrayLike) -> list[str]:
    """
    Return what is physically implausible in an estimate: each value beyond `PLAUSIBLE_LIMITS`.

    Parameters
    ----------
    names : list of str
        Parameter names of ``value``.
    value : (n,) array_like
        Reporting units.

    Returns
    -------
    list of str
        One finding per parameter (``'m_x = -2000150 ppm: gain 1 + m ≤ 0, the mirror
        solution'``), empty when the estimate is plausible.
    """
    v = np.asarray(value, dtype=float)
    found = []
    for family, limit in PLAUSIBLE_LIMITS.items():
        unit = FAMILY[family].unit
        for name in FAMILY[family].names:
            x = float(v[names.index(name)])
            if abs(x) <= limit:
                continue
            why = ('gain 1 + m ≤ 0, the mirror solution' if family == 'm' and x <= -1e6
                   else f'beyond ±{limit:g} {unit}')
            found.append(f'{name} = {x:.0f} {unit}: {why}')
    return found


def _unknown_names(options: EstimatorOptions) -> list[str]:
    names = list(PARAMETER_NAMES)
    if options.drift:
        names += list(DRIFT_NAMES)
    if options.chi_mode == 'fixed':
        names += list(jump_names(2))
    return names


def _check_options(options: EstimatorOptions) -> None:
    if not isinstance(options, EstimatorOptions):
        raise EstimationError(f'options must be EstimatorOptions, got {type(options).__name__}')
    if options.initializer not in INITIALIZERS:
        raise EstimationError(f'options.initializer must be one of {INITIALIZERS}, '
                              f'got {options.initializer!r}')
    if options.chi_mode not in CHI_MODES:
        raise EstimationError(f'options.chi_mode must be one of {CHI_MODES}, '
                              f'got {options.chi_mode!r}')
    if options.kalman not in kalman.KALMAN_METHODS:
        raise EstimationError(f'options.kalman must be one of {kalman.KALMAN_METHODS}, '
                              f'got {options.kalman!r}')
    if isinstance(options.max_iterations, bool) or not isinstance(options.max_iterations, int) \
            or options.max_iterations < 1:
        raise EstimationError(f'options.max_iterations must be a positive integer, '
                              f'got {options.max_iterations!r}')
    for name in ('drift', 'fallback'):
        if not isinstance(getattr(options, name), bool):
            raise EstimationError(f'options.{name} must be True or False, '
                                  f'got {getattr(options, name)!r}')
    for name in ('step_tol', 'chi2_rel_tol', 'sigma_phi_arcsec'):
        value = getattr(options, name)
        if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0 \
                or (value == 0 and name != 'sigma_phi_arcsec'):
            raise EstimationError(f'options.{name} must be finite and '
                                  f'{">= 0" if name == "sigma_phi_arcsec" else "> 0"}, '
                                  f'got {value!r}')
    if options.R_n is not None:
        try:
            check_rotation('options.R_n', options.R_n, tol=1e-6)
        except ValueError as exc:
            raise EstimationError(str(exc)) from None


def _check_run(run: RunData, options: EstimatorOptions) -> Stand:
    if not isinstance(run, RunData):
        raise EstimationError(f'run must be RunData, got {type(run).__name__}')
    stand = run.stand
    for i, d in enumerate(run.dwells):
        for name in ('phi', 't_start', 't_end'):
            if not math.isfinite(getattr(d, name)):
                raise EstimationError(f'NaN input: dwell {i} has {name} = {getattr(d, name)!r}')
        for name in ('y', 'cov'):
            if not np.all(np.isfinite(getattr(d, name))):
                raise EstimationError(f'NaN input: dwell {i} has non-finite {name} = '
                                      f'{np.asarray(getattr(d, name)).tolist()}')
        if d.face not in stand.faces:
            raise EstimationError(f'dwell {i} is on face {d.face}, but the stand models faces '
                                  f'{stand.faces} only')
    for j in stand.faces:
        phi = np.array([d.phi for d in run.face(j)])
        if phi.size == 0:
            present = ', '.join(str(f) for f in run.faces) or 'none'
            raise EstimationError(f'face {j} is missing: no dwells on face {j} (faces present: '
                                  f'{present}); the method needs both faces')
        wrapped = np.angle(np.exp(1j * phi))
        distinct = np.unique(np.round(wrapped / DISTINCT_ANGLE_TOL)).size
        if distinct < MIN_DISTINCT_ANGLES:
            raise EstimationError(f'too few distinct table angles on face {j}: {distinct} '
                                  f'(need at least {MIN_DISTINCT_ANGLES} for the '
                                  f'{MIN_DISTINCT_ANGLES} generalized coefficients per channel)')
    if options.chi_mode == 'fixed' and stand.chi_known is None:
        raise EstimationError("chi_mode 'fixed' needs stand.chi_known (the attested axis "
                              'elevation), which is None')
    return stand


def _nominal_R(options: EstimatorOptions) -> Array:
    return np.eye(3) if options.R_n is None else check_rotation('options.R_n', options.R_n, 1e-6)


def _polar_start(model: RunModel, chi0: float) -> Parameters:
    """Start from option 1 (section 4.3): fit y = b + G_m f_F, split G_m = P U, R_n = U^T."""
    stand = model.stand
    rows, ys = [], []
    for j in model.faces:
        f_b = rot_y(chi0) @ np.array([0.0, 0.0, stand.g_ratio])
        f_p = np.einsum('nji,j->ni', rot_x(model.phi[j] + stand.level(j)), f_b)
        f_f = f_p @ rot_z(stand.psi(j))
        rows.append(np.c_[np.ones(len(f_f)), f_f])
        ys.append(model.y_ug[j] * UG)
    X, Y = np.concatenate(rows), np.concatenate(ys)
    coef, *_ = np.linalg.lstsq(X, Y, rcond=None)
    G_m = coef[1:].T
    try:
        P, U = polar(G_m)
    except ValueError as exc:
        raise EstimationError(f'polar initializer failed: the fitted gain matrix is not a '
                              f'scaled rotation ({exc})') from None
    v = np.zeros(N_PARAMETERS)
    v[BLOCKS['b']] = coef[0]
    v[BLOCKS['m']] = np.diag(P) - 1.0
    v[INDEX['eta_xy']] = -(P[0, 1] + P[1, 0])
    v[INDEX['eta_xz']] = -(P[0, 2] + P[2, 0])
    v[INDEX['eta_yz']] = -(P[1, 2] + P[2, 1])
    v[INDEX['chi']] = chi0
    return Parameters(v, U.T)


def starting_point(model: RunModel, options: EstimatorOptions, initializer: str) -> Parameters:
    """Return the start of the iteration: option 0 ('nominal') or 1 ('polar'), section 4.3."""
    chi0 = model.stand.chi_known if model.stand.chi_known is not None \
        and options.chi_mode == 'fixed' else 0.0
    if initializer == 'polar':
        return _polar_start(model, chi0)
    p = Parameters.zeros(_nominal_R(options))
    p.vector[INDEX['chi']] = chi0
    return p


def rebase(params: Parameters) -> Parameters:
    """Return the same orientation with R_n = R_n Exp(e) (re-orthonormalised) and e = 0."""
    R = params.R_n @ exp_so3(params.e)
    u, _, vt = np.linalg.svd(R)
    v = params.vector.copy()
    v[_E] = 0.0
    return Parameters(v, u @ vt)


def _free_mask(names: list[str], options: EstimatorOptions) -> Array:
    free = np.ones(len(names), dtype=bool)
    if options.chi_mode == 'fixed':
        free[names.index('chi')] = False
    return free


def apply_step(params: Parameters, ext: Array, step_report: Array, model: RunModel,
               free: Array) -> tuple[Parameters, Array]:
    """Return parameters and extensions moved by a step of the free unknowns, reporting units."""
    full = np.zeros(model.n)
    full[free] = step_report
    full *= model.scale
    p = Parameters(params.vector + full[:N_PARAMETERS], params.R_n)
    return p, ext + full[N_PARAMETERS:]


def _solve_normal(A: Array, g: Array, names: list[str]) -> tuple[Array, Array]:
    """Solve A x = g for the symmetric information A; raise EstimationError if singular."""
    d = np.sqrt(np.abs(np.diag(A)))
    # Columns at round-off of the largest (cos 90° = 6e-17) carry no information; equilibrated
    # they would look like unit columns.
    zero = d <= max(1e-150, ZERO_COLUMN_RTOL * float(np.max(d, initial=0.0)))
    d = np.where(zero, 1.0, d)
    S = A / np.outer(d, d)
    if not np.any(zero):
        # Cholesky first: cheap, and 1/lambda_min <= trace(S^-1) bounds the conditioning.
        try:
            Linv = np.linalg.inv(np.linalg.cholesky(S))
            Sinv = Linv.T @ Linv
            if np.trace(Sinv) < 1.0 / SINGULAR_RTOL:
                cov = Sinv / np.outer(d, d)
                return cov @ g, cov
        except np.linalg.LinAlgError:
            pass
    w, V = np.linalg.eigh(S)
    bad = w < SINGULAR_RTOL * w[-1]
    if np.any(bad):
        if np.any(zero):
            what = 'the data carry no information on ' + ', '.join(
                n for n, z in zip(names, zero) if z)
        else:
            v = V[:, int(np.argmin(w))]
            order = np.argsort(-np.abs(v))
            what = 'unobservable combination of ' + ', '.join(
                f'{names[i]} ({v[i]:+.2f})' for i in order if abs(v[i]) > 0.1)
        raise EstimationError(f'singular design: rank {int(np.sum(~bad))} of {len(names)} '
                              f'unknowns; {what} (check gamma, the plan and the options)')
    Sinv = (V / w) @ V.T
    cov = Sinv / np.outer(d, d)
    return cov @ g, cov


def normal_covariance(jacobian: npt.ArrayLike, noise_weights: npt.ArrayLike,
                      names: list[str]) -> Array:
    """
    Return (H^T W H)^-1 for dwell-level Jacobian columns; raise if they are not all observable.

    Parameters
    ----------
    jacobian : (3 N, n) array_like
        d h / d unknowns, ug per reporting unit, dwell-major rows (as `Estimate.jacobian`).
    noise_weights : (N, 3, 3) array_like
        Per-dwell R_k^-1, 1/ug^2.
    names : list of str
        Names of the n columns, for the error message.

    Returns
    -------
    covariance : (n, n) ndarray
        Reporting units.

    Raises
    ------
    EstimationError
        The columns are rank deficient; the message names the rank and the unobservable
        parameters or combination.

    """
    W = np.asarray(noise_weights, dtype=float)
    J = np.asarray(jacobian, dtype=float).reshape(W.shape[0], 3, -1)
    if J.shape[2] != len(names):
        raise EstimationError(f'jacobian has {J.shape[2]} columns but {len(names)} names')
    A = np.einsum('kai,kab,kbj->ij', J, W, J)
    return _solve_normal(0.5 * (A + A.T), np.zeros(len(names)), names)[1]


def step_a(model: RunModel, params: Parameters, ext: Array, sigma_phi: float,
           method: str) -> tuple[dict[int, kalman.CoefficientFit], dict[int, Array], float]:
    """
    Fit the per-face coefficient corrections at ``params`` (step (a), section 4.4).

    Returns
    -------
    fits : dict face -> kalman.CoefficientFit
        Corrections and their information, ug.
    coefficients : dict face -> (15,) or (18,) ndarray
        The coefficients at ``params`` the corrections refer to, ug.
    chi2 : float
        Sum of r^T R^-1 r at ``params``.

    """
    fits, coeffs = {}, {}
    chi2 = 0.0
    for j in model.faces:
        c = model.coefficients(j, params, ext)
        z = model.y_ug[j] - model.H[j] @ c
        R = model.noise(j, params, sigma_phi)
        chi2 += float(np.einsum('ka,kab,kb->', z, np.linalg.inv(R), z))
        try:
            fits[j] = kalman.fit(model.H[j], z, R, method)
        except kalman.KalmanError as exc:
            raise EstimationError(f'face {j}: {exc}') from None
        coeffs[j] = c
    return fits, coeffs, chi2


def _chi2(model: RunModel, params: Parameters, ext: Array, sigma_phi: float) -> float:
    total = 0.0
    for j in model.faces:
        z = model.y_ug[j] - model.H[j] @ model.coefficients(j, params, ext)
        R = model.noise(j, params, sigma_phi)
        total += float(np.einsum('ka,kab,kb->', z, np.linalg.inv(R), z))
    return total


def _two_step(model: RunModel, options: EstimatorOptions, start: Parameters,
              free: Array) -> tuple[Parameters, Array, list[dict[str, Any]], bool, bool,
                                    dict[int, kalman.CoefficientFit], dict[int, Array]]:
    """Iterate steps (a) and (b); return params, ext, iterations, converged, diverged, ..."""
    sigma_phi = options.sigma_phi_arcsec * ARCSEC
    names = [n for n, f in zip(model.names, free) if f]
    params, ext = rebase(start), np.zeros(model.n - N_PARAMETERS)
    iterations: list[dict[str, Any]] = []
    increases = 0
    fits: dict[int, kalman.CoefficientFit] = {}
    coeffs: dict[int, Array] = {}
    for it in range(1, options.max_iterations + 1):
        fits, coeffs, chi2_before = step_a(model, params, ext, sigma_phi, options.kalman)
        A = np.zeros((len(names), len(names)))
        g = np.zeros(len(names))
        for j in model.faces:
            J = model.jacobian(j, params)[:, free]
            WJ = fits[j].information @ J
            A += J.T @ WJ
            g += WJ.T @ fits[j].x
        step, cov = _solve_normal(0.5 * (A + A.T), g, names)
        params, ext = apply_step(params, ext, step, model, free)
        params = rebase(params)
        chi2 = _chi2(model, params, ext, sigma_phi)
        ratio = float(np.max(np.abs(step) / np.sqrt(np.diag(cov))))
        iterations.append({'iteration': it, 'max_step_over_sigma': ratio, 'chi2': chi2})
        increases = increases + 1 if chi2 > chi2_before * (1 + 1e-9) + 1e-12 else 0
        if increases >= 2:
            return params, ext, iterations, False, True, fits, coeffs
        if ratio < options.step_tol \
                and abs(chi2 - chi2_before) <= options.chi2_rel_tol * max(chi2, 1.0):
            return params, ext, iterations, True, False, fits, coeffs
    return params, ext, iterations, False, False, fits, coeffs


def finish(model: RunModel, options: EstimatorOptions, params: Parameters, ext: Array,
           free: Array, iterations: list[dict[str, Any]], converged: bool,
           fits: dict[int, kalman.CoefficientFit], coeffs: dict[int, Array], method: str,
           initializer: str, restarted: bool, restart_reason: str = '') -> Estimate:
    """Return the `Estimate` at a solution: residuals, Jacobian, weights and covariance."""
    sigma_phi = options.sigma_phi_arcsec * ARCSEC
    n_dwell = len(model.run.dwells)
    jac = np.zeros((n_dwell, 3, model.n))
    weights = np.zeros((n_dwell, 3, 3))
    h = np.zeros((n_dwell, 3))
    for j in model.faces:
        idx = model.index[j]
        c = model.coefficients(j, params, ext)
        jac[idx] = np.einsum('kai,in->kan', model.H[j], model.jacobian(j, params))
        weights[idx] = np.linalg.inv(model.noise(j, params, sigma_phi))
        h[idx] = model.H[j] @ c
    y = np.zeros((n_dwell, 3))
    for j in model.faces:
        y[model.index[j]] = model.y_ug[j]
    r = y - h
    chi2 = float(np.einsum('ka,kab,kb->', r, weights, r))
    J = jac.reshape(3 * n_dwell, model.n)
    names_free = [n for n, f in zip(model.names, free) if f]
    cov_free = normal_covariance(jac[:, :, free], weights, names_free)
    cov = np.zeros((model.n, model.n))
    free_idx = np.flatnonzero(free)
    cov[np.ix_(free_idx, free_idx)] = cov_free
    value = np.zeros(model.n)
    value[:N_PARAMETERS] = params.vector / model.scale[:N_PARAMETERS]
    value[N_PARAMETERS:] = ext / model.scale[N_PARAMETERS:]
    C = params.C_stand_block
    value[_E] = log_so3(_nominal_R(options).T @ C) / ARCSEC
    return Estimate(
        names=list(model.names), value=value, covariance=cov, sigma=np.sqrt(np.diag(cov)),
        C_stand_block=C, params=params, iterations=iterations, converged=converged,
        chi2=chi2, dof=3 * n_dwell - int(np.sum(free)), residuals_ug=r,
        face_coefficients={j: coeffs[j] + fits[j].x for j in fits},
        face_information={j: fits[j].information for j in fits}, jacobian=J,
        noise_weights=weights, free=free, t_ref=model.t_ref, method=method,
        initializer=initializer, restarted=restarted, restart_reason=restart_reason,
        extensions=ext.copy())


def prepare(run: RunData, options: EstimatorOptions) -> tuple[RunModel, Array]:
    """Check the options and the run; return the run's problem and the free-unknown mask."""
    _check_options(options)
    stand = _check_run(run, options)
    names = _unknown_names(options)
    t_ref = float(np.mean([d.t_mid for d in run.dwells]))
    model = RunModel(run, stand, names, t_ref)
    return model, _free_mask(names, options)


def estimate(run: RunData, options: Optional[EstimatorOptions] = None) -> Estimate:
    """
    Estimate the block parameters of ``run`` with the two-step iteration (section 4).

    Parameters
    ----------
    run : RunData
        Dwells of both faces and the stand inputs.
    options : EstimatorOptions, optional

    Returns
    -------
    Estimate

    Raises
    ------
    EstimationError
        A face missing, fewer than 5 distinct angles on a face, non-finite input, bad
        options, or a singular design; the message names the problem.

    """
    options = options or EstimatorOptions()
    model, free = prepare(run, options)
    initializer = options.initializer
    start = starting_point(model, options, initializer)
    params, ext, iterations, converged, diverged, fits, coeffs = \
        _two_step(model, options, start, free)
    found = implausible(list(model.names), params.vector / model.scale[:N_PARAMETERS])
    reason = 'diverged' if diverged else '; '.join(found)
    restarted = False
    if reason and options.fallback and initializer != 'polar':
        initializer, restarted = 'polar', True
        start = starting_point(model, options, initializer)
        params, ext, more, converged, diverged, fits, coeffs = \
            _two_step(model, options, start, free)
        iterations = iterations + more
    return finish(model, options, params, ext, free, iterations, converged, fits, coeffs,
                  'two-step', initializer, restarted, reason if restarted else '')
