"""Monte Carlo validation of the estimator and its error bars (METHOD.md §6.5).

Averaged dwells are made directly from ``model.predict`` with seeded noise (no virtual stand):
per run a truth is drawn, the stand quantities the estimator is told carry their prior errors
(λ assumed 0, Δ and G with errors), the table reading carries its noise, and the estimate is
compared with the truth in units of its predicted total σ.
"""

from dataclasses import dataclass, field
import math
from typing import Callable, Sequence

import numpy as np
import numpy.typing as npt

from bacal_core.geometry import log_so3
from bacal_core.method.solver import Estimate, estimate, EstimatorOptions
from bacal_core.model import Parameters, predict, Stand
from bacal_core.run.dwell import Dwell, RunData
from bacal_core.run.plan import Plan
from bacal_core.uncertainty.covariance import consider_covariance, Priors
from bacal_core.units import ARCSEC, G0, INDEX, PARAMETER_NAMES, PPM, UG

Array = npt.NDArray[np.float64]

_E = slice(INDEX['e_x'], INDEX['e_z'] + 1)
#: G of St Petersburg (METHOD.md §1.1).
G_ST_PETERSBURG = 9.8192 / G0


@dataclass(frozen=True)
class Protocol:
    """Draws and errors of one Monte Carlo run (defaults: METHOD.md §6.5).

    Attributes
    ----------
    b_ug, m_ppm, eta_arcsec, k_ug_g2, beta_arcsec, chi_arcsec, delta_arcsec : float
        1σ of the truth draws (k for k_i and k_il alike).
    misalignment_max_deg : float
        Block misalignment uniform in [0, this] about a random axis.
    lambda_sigma_arcsec, delta_told_sigma_arcsec, g_sigma_ppm : float
        Errors of what the estimator is told: λ (true λ drawn, told 0), Δ, G.
    sigma_a_ug : float
        White noise of each averaged output, μg.
    sigma_phi_arcsec : float
        Table-reading noise, arcsec.
    averaging_s, settle_s : float
        Dwell timing (times only label the dwells here).
    """

    b_ug: float = 1000.0
    m_ppm: float = 1000.0
    eta_arcsec: float = 300.0
    k_ug_g2: float = 30.0
    beta_arcsec: float = 20.0
    chi_arcsec: float = 20.0
    delta_arcsec: float = 30.0
    misalignment_max_deg: float = 5.0
    lambda_sigma_arcsec: float = 0.5
    delta_told_sigma_arcsec: float = 0.5
    g_sigma_ppm: float = 1.0
    sigma_a_ug: float = 1.0
    sigma_phi_arcsec: float = 0.2
    averaging_s: float = 200.0
    settle_s: float = 60.0
    g_ratio: float = G_ST_PETERSBURG

    @property
    def priors(self) -> Priors:
        """Return the priors that describe the told-value errors of this protocol."""
        return Priors(lambda_sigma_arcsec=self.lambda_sigma_arcsec,
                      delta_sigma_arcsec=self.delta_told_sigma_arcsec,
                      g_sigma_ppm=self.g_sigma_ppm)


@dataclass
class Truth:
    """One drawn truth: block parameters, the true stand and the stand the estimator is told."""

    params: Parameters
    stand: Stand
    told: Stand


def draw_truth(rng: np.random.Generator, protocol: Protocol = Protocol()) -> Truth:
    """Draw a block and stand truth per ``protocol`` (METHOD.md §6.5)."""
    sig = {'b': protocol.b_ug, 'm': protocol.m_ppm, 'eta': protocol.eta_arcsec,
           'k': protocol.k_ug_g2, 'beta': protocol.beta_arcsec, 'chi': protocol.chi_arcsec}
    report = {}
    for name in PARAMETER_NAMES:
        family = name.split('_')[0]
        report[name] = sig.get(family, 0.0) * rng.standard_normal()
    params = Parameters.from_report(report)
    axis = rng.standard_normal(3)
    angle = math.radians(protocol.misalignment_max_deg) * rng.random()
    params.vector[_E] = axis / np.linalg.norm(axis) * angle
    delta = protocol.delta_arcsec * rng.standard_normal() * ARCSEC
    lambdas = tuple(protocol.lambda_sigma_arcsec * rng.standard_normal(2) * ARCSEC)
    stand = Stand(delta=delta, lambdas=lambdas, g_ratio=protocol.g_ratio)
    told = Stand(delta=delta + protocol.delta_told_sigma_arcsec * ARCSEC * rng.standard_normal(),
                 lambdas=(0.0, 0.0),
                 g_ratio=protocol.g_ratio * (1.0 + protocol.g_sigma_ppm * PPM
                                             * rng.standard_normal()))
    return Truth(params, stand, told)


def synthesize_run(truth: Truth, plan: Plan, rng: np.random.Generator,
                   protocol: Protocol = Protocol(),
                   bias_jump_ug: Sequence[float] = (0.0, 0.0, 0.0),
                   output: Callable[[Array, int], Array] | None = None) -> RunData:
    """Return the averaged dwells of ``plan`` for ``truth``, as the estimator would get them.

    Parameters
    ----------
    truth : Truth
    plan : Plan
    rng : numpy.random.Generator
        Noise source (seed it).
    protocol : Protocol
        Noise levels and timing.
    bias_jump_ug : sequence of 3 float
        Bias change x, y, z added to every face-2 output (a discontinuity between set-ups), μg.
    output : callable (phi (N,) rad, face) -> (N, 3) g0, optional
        Noise-free truth output at true table angles; default ``model.predict`` with the
        truth (another truth model, e.g. the torsion bending of METHOD.md §7, plugs in here).

    Returns
    -------
    RunData
        Dwells in plan order with ``y`` in m/s², ``cov`` = σ_a² I, the stand ``truth.told``.
    """
    jump = np.asarray(bias_jump_ug, dtype=float) * UG
    if jump.shape != (3,):
        raise ValueError(f'bias_jump_ug must hold 3 values, got {bias_jump_ug!r}')
    sigma_y = protocol.sigma_a_ug * UG * G0
    cov = np.eye(3) * sigma_y ** 2
    dwells = []
    t = 0.0
    for pos in plan.positions:
        phi_true = pos.phi + protocol.sigma_phi_arcsec * ARCSEC * rng.standard_normal()
        if output is None:
            y = predict(np.array([phi_true]), pos.face, truth.params, truth.stand)[0]
        else:
            y = np.asarray(output(np.array([phi_true]), pos.face), dtype=float)[0]
        if pos.face == 2:
            y = y + jump
        y = y * G0 + sigma_y * rng.standard_normal(3)
        t += protocol.settle_s
        dwells.append(Dwell(face=pos.face, phi=pos.phi, y=y, cov=cov, t_start=t,
                            t_end=t + protocol.averaging_s, n_samples=int(protocol.averaging_s)))
        t += protocol.averaging_s
    return RunData(dwells, truth.told, {'source': 'bacal_core.validation.montecarlo'})


def estimation_error(est: Estimate, truth: Truth) -> Array:
    """Return estimate minus truth of the 24 parameters, reporting units.

    The mounting error is the right perturbation log(C_trueᵀ Ĉ) (the convention of the
    estimate's covariance), not a difference of rotation vectors.
    """
    err = np.array([est.value[est.names.index(n)] for n in PARAMETER_NAMES]) \
        - np.array([truth.params.report()[n] for n in PARAMETER_NAMES])
    C_true = truth.params.C_stand_block
    err[_E] = log_so3(C_true.T @ est.C_stand_block) / ARCSEC
    return err


@dataclass
class Trial:
    """One Monte Carlo run: error, covariances and convergence."""

    error: Array
    total: Array
    noise: Array
    iterations: int
    converged: bool
    estimate: Estimate = field(repr=False)
    run: RunData = field(repr=False)
    truth: Truth = field(repr=False)


def run_trial(seed: int, plan: Plan | None = None, protocol: Protocol = Protocol(),
              options: EstimatorOptions | None = None) -> Trial:
    """Draw, synthesize, estimate and compare one run (seeded by ``seed``)."""
    rng = np.random.default_rng(seed)
    plan = plan or Plan.build('thesis')
    truth = draw_truth(rng, protocol)
    run = synthesize_run(truth, plan, rng, protocol)
    options = options or EstimatorOptions(max_iterations=10,
                                          sigma_phi_arcsec=protocol.sigma_phi_arcsec)
    est = estimate(run, options)
    cov = consider_covariance(run, est, protocol.priors)
    if cov.names != list(PARAMETER_NAMES):
        raise ValueError(f'Monte Carlo expects the 24 parameters, the estimate has {cov.names}')
    return Trial(estimation_error(est, truth), cov.total, cov.noise, len(est.iterations),
                 est.converged, est, run, truth)


@dataclass
class Summary:
    """Statistics of many trials (METHOD.md §6.5 acceptance quantities).

    Attributes
    ----------
    errors : (n_runs, 24) ndarray
    predicted_sigma : (24,) ndarray
        RMS over runs of the predicted total σ.
    mean_over_sigma : (24,) ndarray
        Mean error / predicted σ.
    spread_ratio : (24,) ndarray
        MC standard deviation / predicted σ.
    nees : (n_runs,) ndarray
        eᵀ P⁻¹ e with the total covariance.
    nees_noise_only : (n_runs,) ndarray
        The same with the noise-only covariance.
    iterations : (n_runs,) ndarray of int
    converged : (n_runs,) ndarray of bool
    """

    errors: Array
    predicted_sigma: Array
    nees: Array
    nees_noise_only: Array
    iterations: npt.NDArray[np.int64]
    converged: npt.NDArray[np.bool_]

    @property
    def mean_over_sigma(self) -> Array:
        """Return the mean error over the predicted σ per parameter."""
        return self.errors.mean(axis=0) / self.predicted_sigma

    @property
    def spread_ratio(self) -> Array:
        """Return the MC standard deviation over the predicted σ per parameter."""
        return self.errors.std(axis=0, ddof=1) / self.predicted_sigma

    def table(self) -> str:
        """Return a Markdown table of the per-parameter statistics."""
        lines = ['| parameter | predicted σ | mean / σ | MC std / σ |', '|---|---|---|---|']
        for i, n in enumerate(PARAMETER_NAMES):
            lines.append(f'| {n} | {self.predicted_sigma[i]:.3f} | '
                         f'{self.mean_over_sigma[i]:+.3f} | {self.spread_ratio[i]:.3f} |')
        return '\n'.join(lines)


def summarize(trials: Sequence[Trial]) -> Summary:
    """Collect the acceptance statistics of ``trials``."""
    errors = np.array([t.error for t in trials])
    sig = np.sqrt(np.mean([np.diag(t.total) for t in trials], axis=0))
    nees = np.array([t.error @ np.linalg.solve(t.total, t.error) for t in trials])
    nees_n = np.array([t.error @ np.linalg.solve(t.noise, t.error) for t in trials])
    return Summary(errors, sig, nees, nees_n, np.array([t.iterations for t in trials]),
                   np.array([t.converged for t in trials]))
