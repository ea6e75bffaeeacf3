"""Monte Carlo validation of the estimator and its error bars (docs/method.md §6.5).

Averaged dwells are made directly from ``model.predict`` with seeded noise (no virtual stand):
per run a truth is drawn, the stand quantities the estimator is told carry their prior errors
(λ assumed 0, Δ and G with errors), the table reading carries its noise, and the estimate is
compared with the truth in units of its predicted total σ.

The set-up defaults are the production configuration: the estimator runs with
`EstimatorOptions()` (what the estimator node and replay use), each averaged output has the
noise of `NoiseModel()` at the production dwell time (σ² = N²/T + B², the floor B that the node
adds to every dwell covariance), and the priors are `Priors()`.
"""

from dataclasses import dataclass, field, replace
import math
from typing import Callable, Sequence

import numpy as np
import numpy.typing as npt

from bacal_core.geometry import log_so3
from bacal_core.method.solver import Estimate, estimate, EstimatorOptions
from bacal_core.model import Parameters, predict, Stand
from bacal_core.parameters import BLOCKS, PARAMETER_NAMES, PARAMETERS
from bacal_core.run.dwell import Dwell, RunData
from bacal_core.run.plan import Plan
from bacal_core.run.settings import RunSettings
from bacal_core.uncertainty.covariance import consider_covariance, NoiseModel, Priors
from bacal_core.units import ARCSEC, G0, PPM, UG

Array = npt.NDArray[np.float64]

_E = BLOCKS['e']
#: G of St Petersburg (docs/method.md §1.1).
G_ST_PETERSBURG = 9.8192 / G0


@dataclass(frozen=True)
class MonteCarloSetup:
    """Draws and errors of one Monte Carlo run (truth spread: docs/method.md §6.5).

    Attributes
    ----------
    b_ug, m_ppm, eta_arcsec, k_ug_g2, beta_arcsec, chi_arcsec, delta_arcsec : float
        1σ of the truth draws (k for k_i and k_il alike).
    misalignment_max_deg : float
        Block misalignment uniform in [0, this] about a random axis.
    lambda_sigma_arcsec, delta_told_sigma_arcsec, g_sigma_ppm : float
        Errors of what the estimator is told: λ (true λ drawn, told 0), Δ, G; the defaults are
        those of `Priors`.
    noise : NoiseModel
        Noise of each averaged output over ``averaging_s`` (drawn and told alike).
    sigma_phi_arcsec : float
        Table-reading noise, arcsec; the default is the one the estimator assumes.
    averaging_s, settle_s : float
        Dwell timing, s; the defaults are the run logic's.
    g_ratio : float
        Local gravity over g0.
    """

    b_ug: float = 1000.0
    m_ppm: float = 1000.0
    eta_arcsec: float = 300.0
    k_ug_g2: float = 30.0
    beta_arcsec: float = 20.0
    chi_arcsec: float = 20.0
    delta_arcsec: float = 30.0
    misalignment_max_deg: float = 5.0
    lambda_sigma_arcsec: float = Priors.lambda_sigma_arcsec
    delta_told_sigma_arcsec: float = Priors.delta_sigma_arcsec
    g_sigma_ppm: float = Priors.g_sigma_ppm
    noise: NoiseModel = NoiseModel()
    sigma_phi_arcsec: float = EstimatorOptions.sigma_phi_arcsec
    averaging_s: float = RunSettings.dwell_s
    settle_s: float = RunSettings.settle_s
    g_ratio: float = G_ST_PETERSBURG

    @property
    def sigma_a_ug(self) -> float:
        """Return σ of one averaged output, μg."""
        return self.noise.sigma(self.averaging_s)

    @property
    def priors(self) -> Priors:
        """Return the priors that describe the told-value errors of this set-up."""
        return Priors(lambda_sigma_arcsec=self.lambda_sigma_arcsec,
                      delta_sigma_arcsec=self.delta_told_sigma_arcsec,
                      g_sigma_ppm=self.g_sigma_ppm)

    def options(self) -> EstimatorOptions:
        """Return the production estimator options, told this set-up's table noise."""
        return replace(EstimatorOptions(), sigma_phi_arcsec=self.sigma_phi_arcsec)


@dataclass
class Truth:
    """One drawn truth: block parameters, the true stand and the stand the estimator is told."""

    params: Parameters
    stand: Stand
    told: Stand


def draw_truth(rng: np.random.Generator, setup: MonteCarloSetup = MonteCarloSetup()) -> Truth:
    """Draw a block and stand truth per ``setup`` (docs/method.md §6.5)."""
    sig = {'b': setup.b_ug, 'm': setup.m_ppm, 'eta': setup.eta_arcsec, 'k': setup.k_ug_g2,
           'k_cross': setup.k_ug_g2, 'beta': setup.beta_arcsec, 'chi': setup.chi_arcsec}
    report = {p.name: sig.get(p.family, 0.0) * rng.standard_normal() for p in PARAMETERS}
    params = Parameters.from_report(report)
    axis = rng.standard_normal(3)
    angle = math.radians(setup.misalignment_max_deg) * rng.random()
    params.vector[_E] = axis / np.linalg.norm(axis) * angle
    delta = setup.delta_arcsec * rng.standard_normal() * ARCSEC
    lambdas = tuple(setup.lambda_sigma_arcsec * rng.standard_normal(2) * ARCSEC)
    stand = Stand(delta=delta, lambdas=lambdas, g_ratio=setup.g_ratio)
    told = Stand(delta=delta + setup.delta_told_sigma_arcsec * ARCSEC * rng.standard_normal(),
                 lambdas=(0.0, 0.0),
                 g_ratio=setup.g_ratio * (1.0 + setup.g_sigma_ppm * PPM
                                          * rng.standard_normal()))
    return Truth(params, stand, told)


def synthesize_run(truth: Truth, plan: Plan, rng: np.random.Generator,
                   setup: MonteCarloSetup = MonteCarloSetup(),
                   bias_jump_ug: Sequence[float] = (0.0, 0.0, 0.0),
                   output: Callable[[Array, int], Array] | None = None) -> RunData:
    """Return the averaged dwells of ``plan`` for ``truth``, as the estimator would get them.

    Parameters
    ----------
    truth : Truth
    plan : Plan
    rng : numpy.random.Generator
        Noise source (seed it).
    setup : MonteCarloSetup
        Noise levels and timing.
    bias_jump_ug : sequence of 3 float
        Bias change x, y, z added to every face-2 output (a discontinuity between set-ups), μg.
    output : callable (phi (N,) rad, face) -> (N, 3) g0, optional
        Noise-free truth output at true table angles; default ``model.predict`` with the
        truth (another truth model, e.g. the torsion bending of docs/method.md §7, plugs in here).

    Returns
    -------
    RunData
        Dwells in plan order with ``y`` in m/s², ``cov`` = σ_a² I, the stand ``truth.told``.
    """
    jump = np.asarray(bias_jump_ug, dtype=float) * UG
    if jump.shape != (3,):
        raise ValueError(f'bias_jump_ug must hold 3 values, got {bias_jump_ug!r}')
    sigma_y = setup.sigma_a_ug * UG * G0
    cov = np.eye(3) * sigma_y ** 2
    dwells = []
    t = 0.0
    for pos in plan.positions:
        phi_true = pos.phi + setup.sigma_phi_arcsec * ARCSEC * rng.standard_normal()
        if output is None:
            y = predict(np.array([phi_true]), pos.face, truth.params, truth.stand)[0]
        else:
            y = np.asarray(output(np.array([phi_true]), pos.face), dtype=float)[0]
        if pos.face == 2:
            y = y + jump
        y = y * G0 + sigma_y * rng.standard_normal(3)
        t += setup.settle_s
        dwells.append(Dwell(face=pos.face, phi=pos.phi, y=y, cov=cov, t_start=t,
                            t_end=t + setup.averaging_s, n_samples=int(setup.averaging_s)))
        t += setup.averaging_s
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


def run_trial(seed: int, plan: Plan | None = None, setup: MonteCarloSetup = MonteCarloSetup(),
              options: EstimatorOptions | None = None) -> Trial:
    """Draw, synthesize, estimate and compare one run (seeded by ``seed``).

    ``options`` default to the production ones (`MonteCarloSetup.options`).
    """
    rng = np.random.default_rng(seed)
    plan = plan or Plan.build('thesis')
    truth = draw_truth(rng, setup)
    run = synthesize_run(truth, plan, rng, setup)
    options = options or setup.options()
    est = estimate(run, options)
    cov = consider_covariance(run, est, setup.priors)
    if cov.names != list(PARAMETER_NAMES):
        raise ValueError(f'Monte Carlo expects the 24 parameters, the estimate has {cov.names}')
    return Trial(estimation_error(est, truth), cov.total, cov.noise, len(est.iterations),
                 est.converged, est, run, truth)


@dataclass
class Summary:
    """Statistics of many trials (docs/method.md §6.5 acceptance quantities).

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
