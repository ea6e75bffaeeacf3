"""The calibration pipeline facade: estimate, total covariance, accuracy, diagnostics, file.

``calibrate(run, options, priors, provenance)`` is what the estimator node, replay and the demo
call. Its `CalibrationResult` carries everything the calibration file and the report need:

- the estimate (two-step, docs/method.md §4) and, optionally, the LM cross-check difference (§4.7);
- noise-only and total covariance with the consider terms of λ, Δ, G (and χ when fixed), §6.2;
- per-parameter pass/fail against the proposed requirements of §5.4 and the one overall
  `Verdict` of the calibration (written into the file's ``accuracy`` section, and its status
  and reasons into the ``acceptance`` section);
- the working-envelope accuracy over the ±10° and ±45° tilt caps (max and RMS per axis), §6.3;
- residuals, χ², redundant-pair z-scores, the bias-jump test, 3φ/4φ harmonics and the control
  test (§4.8), and the iterations;
- when a face-2 bias jump is flagged with χ estimated, the χ-fixed estimate of the same run at
  the stand's attested χ (`CalibrationResult.alternative`, the file's ``alternative`` section).
  It is shown beside the calibration, never in its place: the calibration stays the
  χ-estimated one, not accepted, with the reason and the replay command.

``CalibrationResult.to_yaml()`` gives the ``bacal-calibration/1`` file text (docs/interface.md
§3, `calfile.format_calibration`).
"""

from dataclasses import dataclass, field, replace
import math
from typing import Any, Sequence

import numpy as np
import numpy.typing as npt

from bacal_core.files.calfile import format_calibration
from bacal_core.geometry import log_so3
from bacal_core.method.crosscheck import estimate_lm
from bacal_core.method.diagnostics import Diagnostics, evaluate, Z_LIMIT
from bacal_core.method.noise import CORRELATION_LAGS, dwell_correlation
from bacal_core.method.solver import (Estimate, estimate, EstimationError, EstimatorOptions,
                                      implausible)
from bacal_core.model import model_matrix
from bacal_core.parameters import ENVELOPE_TARGETS_UG, REPORT_UNITS, REQUIREMENTS
from bacal_core.provenance import software_version
from bacal_core.run.dwell import Dwell, RunData
from bacal_core.uncertainty.covariance import consider_covariance, ConsiderCovariance, Priors
from bacal_core.uncertainty.envelope import (DEFAULT_CAPS_DEG, EnvelopeAccuracy,
                                             working_envelope_errors)
from bacal_core.units import ARCSEC, G0

Array = npt.NDArray[np.float64]


class CalibrationError(ValueError):
    """The pipeline cannot produce a calibration (bad inputs; the message names them)."""


@dataclass(frozen=True)
class Verdict:
    """The one acceptance of a calibration: every check by label, what failed and the result.

    Written into the calibration file's ``accuracy`` section (``checks``, ``failed``,
    ``passed``) and ``acceptance`` section (``status``, ``reasons``); the report displays it
    and does not judge again. Only an accepted calibration ends a run or a replay with 0.

    Attributes
    ----------
    checks : dict label -> bool
        In this order: ``'plan complete'`` (when the plan is known), each §5.4 requirement
        (``'<name> σ'``), each working-envelope target (``'±<cap>° cap'``), ``'χ²'`` (below
        its 99 % limit), ``'convergence'``, ``'physically plausible'`` (`solver.implausible`:
        no mirror solution), each redundant pair (its name) and bias jump
        (``'jump_b_<channel>'``) within 3σ, and the control test (``'control test'``) when
        there is one.
    details : dict label -> str
        For each failed check, what was found (figures and units).
    """

    checks: dict[str, bool]
    details: dict[str, str] = field(default_factory=dict)

    @classmethod
    def of(cls, requirements: dict[str, dict[str, Any]], envelope: dict[float, EnvelopeAccuracy],
           diagnostics: Diagnostics, estimate: Estimate,
           plan_missing: Sequence[str] | None = None, chi_note: str = '',
           chi_arcsec: float | None = None) -> 'Verdict':
        """Collect the checks of one calibration (see `CalibrationResult`).

        ``chi_note`` says where the χ-fixed estimate is (or why there is none) and
        ``chi_arcsec`` is the attested χ the replay command names (``X`` when unknown); both
        go into the text of a flagged bias jump.
        """
        checks: dict[str, bool] = {}
        details: dict[str, str] = {}

        def check(label: str, ok: bool, detail: str) -> None:
            checks[label] = bool(ok)
            if not ok:
                details[label] = detail

        if plan_missing is not None:
            check('plan complete', not plan_missing, 'no accepted dwell at '
                  + ', '.join(plan_missing))
        for name, r in requirements.items():
            check(f'{name} σ', r['passed'], f'σ {r["sigma"]:.3g} {r["unit"]} above the '
                  f'requirement {r["requirement"]:g} {r["unit"]}')
        for cap, acc in envelope.items():
            if cap in ENVELOPE_TARGETS_UG:
                worst = float(np.max(acc.max_ug[:2]))
                check(f'±{cap:g}° cap', worst <= ENVELOPE_TARGETS_UG[cap],
                      f'horizontal error up to {worst:.3g} μg, target '
                      f'{ENVELOPE_TARGETS_UG[cap]:.3g} μg')
        d = diagnostics
        check('χ²', d.chi2_ok, f'{d.chi2:.1f} above its 99 % limit {d.chi2_limit:.1f} '
              f'({d.dof} dof): the model does not fit the data')
        check('convergence', estimate.converged,
              f'the iteration stopped after {len(estimate.iterations)} iteration(s) without '
              'converging')
        found = implausible(list(estimate.names), estimate.value)
        check('physically plausible', not found, '; '.join(found))
        for name, p in d.redundant_pairs.items():
            check(name, p.ok, f'faces 1 and 2 differ by {p.difference:.3g} {p.unit} '
                  f'(|z| = {abs(p.z):.1f} > {Z_LIMIT:g})')
        for ch, j in d.bias_jump.items():
            check(f'jump_b_{ch}', not j['flagged'],
                  f'face-2 bias jump {j["value_ug"]:.2f} ± {j["sigma_ug"]:.2f} μg '
                  f'(|z| = {abs(j["z"]):.1f} > {Z_LIMIT:g}): the bias changed between the faces '
                  f'(power cycle, shock); {chi_note}re-estimate with χ fixed at the attested '
                  'value: ./bacal replay RECORDING --chi fixed --chi-arcsec '
                  + ('X' if chi_arcsec is None else f'{chi_arcsec:g}'))
        if d.control is not None:
            worst = float(np.max(d.control.max_abs_ug[:2]))
            check('control test', d.control.passed, f'horizontal residual up to {worst:.3g} μg, '
                  f'limit {d.control.limit_ug:.3g} μg')
        return cls(checks, details)

    @property
    def passed(self) -> bool:
        """Return whether every check passed."""
        return all(self.checks.values())

    @property
    def status(self) -> str:
        """Return ``'accepted'`` or ``'not_accepted'``."""
        return 'accepted' if self.passed else 'not_accepted'

    @property
    def failed(self) -> list[str]:
        """Return the labels of the failed checks, in check order."""
        return [label for label, ok in self.checks.items() if not ok]

    @property
    def reasons(self) -> list[str]:
        """Return one ``'<label>: <what was found>'`` per failed check, in check order."""
        return [f'{label}: {self.details[label]}' if label in self.details else label
                for label in self.failed]


@dataclass
class CalibrationResult:
    """Everything one calibration produced.

    Attributes
    ----------
    run : RunData
    options : EstimatorOptions
    priors : Priors
    provenance : dict
        Caller's provenance (run id, operator, time, source recording, ...), kept as given.
    estimate : solver.Estimate
    covariance : ConsiderCovariance
        Over the estimated parameters.
    names : list of str
        All parameters (the estimate's names), file order.
    value, sigma, sigma_noise : (n,) ndarray
        Reporting units; sigma is the total 1σ (with consider terms). For a held χ the value
        is the attested one and sigma its prior.
    total_covariance, noise_covariance : (n, n) ndarray
        Reporting units, ``names`` order (a held χ has its prior variance and no correlation).
    envelope, envelope_noise : dict cap_deg -> EnvelopeAccuracy
        Total and noise-only working-envelope accuracy.
    diagnostics : Diagnostics
    lm_difference_over_sigma : float or None
        max |two-step − LM| / σ_noise when the cross-check ran.
    plan_missing : list of str or None
        The planned positions without an accepted dwell (``'face 2 at 45°'``); None when no
        plan was given (the ``'plan complete'`` check is then left out).
    alternative : CalibrationResult or None
        The χ-fixed estimate of the same run at the attested χ, made when a bias jump was
        flagged with χ estimated and the stand attests χ (`stand.chi_known` and
        `priors.chi_sigma_arcsec`); None otherwise.
    alternative_error : str or None
        Why that estimate could not be made (the solver's message), if it failed.
    """

    run: RunData
    options: EstimatorOptions
    priors: Priors
    provenance: dict[str, Any]
    estimate: Estimate
    covariance: ConsiderCovariance
    names: list[str]
    value: Array
    sigma: Array
    sigma_noise: Array
    total_covariance: Array
    noise_covariance: Array
    envelope: dict[float, EnvelopeAccuracy]
    envelope_noise: dict[float, EnvelopeAccuracy]
    diagnostics: Diagnostics
    lm_difference_over_sigma: float | None = None
    plan_missing: list[str] | None = None
    alternative: 'CalibrationResult | None' = None
    alternative_error: str | None = None
    _requirements: dict[str, dict[str, Any]] = field(default_factory=dict, repr=False)

    @property
    def C_stand_block(self) -> Array:
        """Return C_{O<-O_k}, (3, 3)."""
        return self.estimate.C_stand_block

    @property
    def requirements(self) -> dict[str, dict[str, Any]]:
        """Return name -> {sigma, requirement, unit, passed} for the parameters of §5.4."""
        if not self._requirements:
            for name, limit in REQUIREMENTS.items():
                if name in self.names:
                    s = float(self.sigma[self.names.index(name)])
                    self._requirements[name] = {'sigma': s, 'requirement': limit,
                                                'unit': REPORT_UNITS[name],
                                                'passed': bool(s <= limit)}
        return self._requirements

    @property
    def envelope_passed(self) -> dict[float, bool]:
        """Return cap -> whether both horizontal axes meet `ENVELOPE_TARGETS_UG`."""
        return {cap: bool(np.all(acc.max_ug[:2] <= ENVELOPE_TARGETS_UG[cap]))
                for cap, acc in self.envelope.items() if cap in ENVELOPE_TARGETS_UG}

    @property
    def verdict(self) -> Verdict:
        """Return the one pass/fail of this calibration."""
        chi = _attested_chi(self.run, self.priors)
        if self.alternative is not None:
            note = "the χ-fixed estimate is in the file's alternative section and the report; "
        elif self.alternative_error is not None:
            note = f'the χ-fixed estimate failed ({self.alternative_error}); '
        elif chi is None:
            note = ('the stand attests no χ (chi_arcsec with chi_sigma_arcsec), so no χ-fixed '
                    'estimate was made; ')
        else:
            note = ''
        return Verdict.of(self.requirements, self.envelope, self.diagnostics, self.estimate,
                          self.plan_missing, note, None if chi is None else chi[0])

    @property
    def jump_flagged(self) -> list[str]:
        """Return the channels whose face-2 bias jump failed its test (χ estimated only)."""
        return [ch for ch, j in self.diagnostics.bias_jump.items() if j['flagged']]

    def alternative_section(self) -> dict[str, Any] | None:
        """Return the file's ``alternative`` section (None without a χ-fixed estimate)."""
        alt = self.alternative
        if alt is None:
            return None
        chi = _attested_chi(self.run, self.priors)
        assert chi is not None
        jumps = ', '.join(f'jump_b_{ch}' for ch in self.jump_flagged)
        verdict = alt.verdict
        return {'reason': f'face-2 bias jump flagged with χ estimated ({jumps}): the biases '
                          'changed between the two set-ups (power cycle, shock); the same run '
                          'estimated with χ held at its attested value and per-face biases',
                'options': {'chi_mode': 'fixed', 'chi_arcsec': chi[0],
                            'chi_sigma_arcsec': chi[1]},
                'parameters': {n: {'value': v, 'sigma': s, 'unit': REPORT_UNITS[n]}
                               for n, (v, s) in alt.report().items()},
                'chi2': alt.diagnostics.chi2, 'dof': alt.diagnostics.dof,
                'verdict': {'status': verdict.status, 'reasons': verdict.reasons}}

    def report(self) -> dict[str, tuple[float, float]]:
        """Return name -> (value, total sigma), reporting units."""
        return {n: (float(v), float(s)) for n, v, s in zip(self.names, self.value, self.sigma)}

    def file_sections(self) -> dict[str, Any]:
        """Return the optional sections of the calibration file (`calfile`)."""
        est, run, stand = self.estimate, self.run, self.run.stand
        A = model_matrix(est.params.eta)
        A_inv = np.linalg.inv(A)
        faces = {f'face{j}': len(run.face(j)) for j in stand.faces}
        durations = [d.t_end - d.t_start for d in run.dwells]
        chi_held = not bool(est.free[est.names.index('chi')])
        d = self.diagnostics
        verdict = self.verdict
        return {
            'acceptance': {'status': verdict.status, 'reasons': verdict.reasons},
            'model': {'A': A, 'A_inv': A_inv, 'T_k_without_CGO': self.C_stand_block @ A_inv,
                      'C_k_rotvec_arcsec': log_so3(self.C_stand_block) / ARCSEC,
                      'equation': 'y = b + M (u + n(u)), u = A f, A = I - H(eta)/2'},
            'stand': {'gamma_deg': math.degrees(stand.gamma),
                      'delta_arcsec': stand.delta / ARCSEC,
                      'delta_sigma_arcsec': self.priors.delta_sigma_arcsec,
                      'level_arcsec': [v / ARCSEC for v in stand.lambdas],
                      'level_sigma_arcsec': self.priors.lambda_sigma_arcsec,
                      'g_local_mps2': stand.g_ratio * G0,
                      'g_sigma_ppm': self.priors.g_sigma_ppm,
                      'chi': {'estimated': not chi_held,
                              'known_arcsec': None if stand.chi_known is None
                              else stand.chi_known / ARCSEC,
                              'sigma_arcsec': self.priors.chi_sigma_arcsec}},
            'run': {'n_dwells': len(run.dwells), 'dwells_per_face': faces,
                    'plan_deg': {f'face{j}': [math.degrees(x.phi) for x in run.face(j)]
                                 for j in stand.faces},
                    'averaging_s': {'min': min(durations), 'max': max(durations)},
                    't_start_s': min(x.t_start for x in run.dwells),
                    't_end_s': max(x.t_end for x in run.dwells),
                    'metadata': run.metadata},
            'estimator': {'method': est.method, 'initializer': est.initializer,
                          'restarted': est.restarted, 'restart_reason': est.restart_reason,
                          'converged': est.converged,
                          'n_iterations': len(est.iterations),
                          'kalman': self.options.kalman, 'drift': self.options.drift,
                          'chi_mode': self.options.chi_mode,
                          'sigma_phi_arcsec': self.options.sigma_phi_arcsec,
                          'lm_difference_over_sigma': self.lm_difference_over_sigma},
            'covariance': {'order': self.names,
                           'units': [REPORT_UNITS[n] for n in self.names],
                           'total': self.total_covariance, 'noise_only': self.noise_covariance,
                           'consider': {'names': self.covariance.consider_names,
                                        'sigma': self.covariance.consider_sigma,
                                        'sensitivity': self.covariance.sensitivity}},
            'accuracy': {'requirements': self.requirements,
                         'envelope_targets_ug': {f'cap_{c:g}deg': t
                                                 for c, t in ENVELOPE_TARGETS_UG.items()},
                         'envelope_passed': {f'cap_{c:g}deg': p
                                             for c, p in self.envelope_passed.items()},
                         'envelope_noise_only': {f'cap_{c:g}deg': a.as_dict()
                                                 for c, a in self.envelope_noise.items()},
                         'checks': verdict.checks, 'failed': verdict.failed,
                         'passed': verdict.passed},
            **({'alternative': alt} if (alt := self.alternative_section()) is not None else {}),
            'envelope': {f'cap_{c:g}deg': a.as_dict() for c, a in self.envelope.items()},
            'diagnostics': {'iterations': [dict(it) for it in est.iterations], **d.as_dict()},
            'residuals': [{'face': int(f), 'phi_deg': math.degrees(float(p)),
                           'ug': [float(v) for v in r], 'normalized': [float(v) for v in z]}
                          for f, p, r, z in zip(d.face, d.phi, d.residuals_ug, d.normalized)],
            **({'control_test': d.control.as_list()} if d.control is not None else {}),
            'provenance': {'software': 'bacal_core', 'version': software_version(),
                           **self.provenance},
        }

    def to_yaml(self) -> str:
        """Return the ``bacal-calibration/1`` file text."""
        return format_calibration(self.report(), self.C_stand_block, self.file_sections())


def _attested_chi(run: RunData, priors: Priors) -> tuple[float, float] | None:
    """Return the stand's attested (χ, σ_χ) in arcsec, None unless both are known."""
    if run.stand.chi_known is None or priors.chi_sigma_arcsec is None:
        return None
    return run.stand.chi_known / ARCSEC, priors.chi_sigma_arcsec


def _embed(names: list[str], free: Array, cov: Array, held_var: dict[str, float]) -> Array:
    full = np.zeros((len(names), len(names)))
    idx = np.flatnonzero(free)
    full[np.ix_(idx, idx)] = cov
    for name, var in held_var.items():
        i = names.index(name)
        full[i, i] = var
    return full


def calibrate(run: RunData, options: EstimatorOptions | None = None,
              priors: Priors | None = None, provenance: dict[str, Any] | None = None,
              control: Sequence[Dwell] | None = None, lm_check: bool = False,
              caps_deg: Sequence[float] = DEFAULT_CAPS_DEG,
              plan_missing: Sequence[str] | None = None,
              correlation_lags: int | None = CORRELATION_LAGS) -> CalibrationResult:
    """Calibrate the block from a run: estimate, covariance, accuracy and diagnostics.

    Parameters
    ----------
    run : RunData
        Dwells of both faces and the stand inputs.
    options : EstimatorOptions, optional
    priors : Priors, optional
        Knowledge of λ, Δ, G (and χ, required when ``options.chi_mode == 'fixed'``).
    provenance : dict, optional
        Carried into the file's ``provenance`` section as given (no clock is read here),
        with ``dwell_correlation`` added when ``correlation_lags`` is not None.
    control : sequence of Dwell, optional
        Control-test dwells; default: the calibration dwells within ±15° (in-sample).
    lm_check : bool
        Also run the LM cross-check (§4.7) and record max |two-step − LM| / σ.
    caps_deg : sequence of float
        Tilt caps of the working envelope, deg.
    plan_missing : sequence of str, optional
        Planned positions without an accepted dwell (the caller knows the plan); given, the
        verdict checks that the plan is complete.
    correlation_lags : int or None
        Neighbour lags of the dwell-to-dwell covariance measured from the residuals
        (`method.noise.dwell_correlation`), which the σ then includes; None treats the dwells
        as independent with the covariance they were weighted with.

    Returns
    -------
    CalibrationResult
        With ``alternative``, the χ-fixed estimate at the stand's attested χ, when χ is
        estimated, a face-2 bias jump is flagged and the stand attests χ.

    Raises
    ------
    CalibrationError
        χ fixed without a χ prior, or bad provenance.
    solver.EstimationError
        The run cannot be estimated (a face missing, too few angles, NaN input, ...).
    """
    options = options or EstimatorOptions()
    priors = priors or Priors()
    provenance = dict(provenance or {})
    if options.chi_mode == 'fixed' and priors.chi_sigma_arcsec is None:
        raise CalibrationError("chi_mode 'fixed' needs priors.chi_sigma_arcsec (the attested "
                               'chi uncertainty) for honest error bars')
    est = estimate(run, options)
    noise_cov = None
    if correlation_lags is not None:
        correlation = dwell_correlation(run, est, correlation_lags)
        noise_cov = correlation.covariance
        provenance.update(correlation.provenance())
    cov = consider_covariance(run, est, priors, noise_cov)
    free = np.asarray(est.free, dtype=bool)
    names = list(est.names)
    held_var = {}
    if not bool(free[names.index('chi')]):
        assert priors.chi_sigma_arcsec is not None
        held_var['chi'] = priors.chi_sigma_arcsec ** 2
    total = _embed(names, free, cov.total, held_var)
    noise = _embed(names, free, cov.noise, held_var)
    value = np.asarray(est.value, dtype=float).copy()
    if held_var:
        assert run.stand.chi_known is not None
        value[names.index('chi')] = run.stand.chi_known / ARCSEC
    env_names = [n for n in names if free[names.index(n)]]
    env = working_envelope_errors({'total': cov.total, 'noise': cov.noise}, est.params,
                                  env_names, caps_deg, run.stand.g_ratio)
    diagnostics = evaluate(run, est, control)
    lm_diff = None
    if lm_check:
        lm = estimate_lm(run, options)
        s = np.sqrt(np.diag(cov.noise))
        diff = (lm.value[free] - est.value[free]) / s
        lm_diff = float(np.max(np.abs(diff)))
    result = CalibrationResult(run, options, priors, provenance, est, cov, names, value,
                               np.sqrt(np.diag(total)), np.sqrt(np.diag(noise)), total, noise,
                               env['total'], env['noise'], diagnostics, lm_diff,
                               None if plan_missing is None else list(plan_missing))
    if (options.chi_mode != 'fixed' and result.jump_flagged
            and _attested_chi(run, priors) is not None):
        try:
            result.alternative = calibrate(run, replace(options, chi_mode='fixed'), priors,
                                           provenance, control, False, caps_deg, plan_missing,
                                           correlation_lags)
        except (EstimationError, CalibrationError) as exc:
            result.alternative_error = str(exc)
    return result
