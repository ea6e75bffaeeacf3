"""What a report shows: `ReportData` read from a calibration file and, optionally, the truth.

The calibration file (``bacal-calibration/1``, docs/interface.md §3) is read with the strict
reader of `bacal_core.files.calfile`; its optional sections are parsed here into reporting units.
The verdicts are the file's own: the pipeline's ``accuracy`` section (``checks``, ``failed``,
``passed``, the per-parameter ``requirements`` and ``envelope_passed``) and the diagnostics'
``chi2_ok``, ``flagged`` and ``significant``; the report never judges a calibration again. A
section the file does not carry is listed in ``missing``, never filled in.

The simulated truth (`bacal_core.files.truth`) adds the estimate against the truth in σ units and
the noise-free control test against the true block on the true stand. One module for the whole
file-to-report reading (a little over 500 lines): each section's parsing uses the same unit and
verdict helpers.

When a face-2 bias jump was flagged with χ estimated, the file's ``alternative`` section (the
χ-fixed estimate of the same run) is read into `Alternative` and shown beside the calibration.
"""

from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from bacal_core.files.calfile import Calibration, CalibrationFileError, read_calibration
from bacal_core.files.truth import Truth, TruthError
from bacal_core.geometry import exp_so3, log_so3
from bacal_core.method.diagnostics import CONTROL_ANGLES_DEG
from bacal_core.model import predict, Stand
from bacal_core.units import ARCSEC, UG

#: Control-test limit of docs/method.md §4.8 item 5 when the file states none: 1″·g₀, μg.
CONTROL_LIMIT_UG = ARCSEC / UG

#: Truth comparison: |estimate − truth| / σ above this is flagged.
TRUTH_FLAG_SIGMA = 3.0

CHANNELS = ('x', 'y', 'z')
MOUNTING = ('e_x', 'e_y', 'e_z')


class ReportError(ValueError):
    """A calibration or truth document cannot be reported on; the message names the key."""


@dataclass(frozen=True)
class ParameterRow:
    """
    One estimated parameter in reporting units, with the file's verdict on its σ.

    Attributes
    ----------
    name, unit : str
    value, sigma : float
        Estimate and total 1σ.
    requirement : float or None
        1σ requirement (``accuracy.requirements``), None where the file states none.
    passed : bool or None
        Whether σ meets it, as the file says.
    """

    name: str
    value: float
    sigma: float
    unit: str
    requirement: float | None = None
    passed: bool | None = None


@dataclass(frozen=True)
class Mounting:
    """
    The block's mounting C_k = C_{O<-O_k} = R_n Exp(e) as the file states it.

    Attributes
    ----------
    C : numpy.ndarray
        (3, 3) ``alignment.C_stand_block``.
    rotvec_arcsec : numpy.ndarray
        (3,) Log(C): the whole rotation from the stand frame [arcsec].
    nominal : numpy.ndarray
        (3, 3) R_n,0 = C Exp(e)ᵀ, the nominal the run was started with (docs/method.md §4.6).
    e_arcsec, sigma_arcsec : numpy.ndarray
        (3,) the file's e_x, e_y, e_z (relative to R_n,0) and their 1σ, which is the σ of a small
        right perturbation C = Ĉ Exp(δe) [arcsec].
    """

    C: np.ndarray
    rotvec_arcsec: np.ndarray
    nominal: np.ndarray
    e_arcsec: np.ndarray
    sigma_arcsec: np.ndarray

    @property
    def angle_deg(self) -> float:
        """Return the angle of the whole rotation [deg]."""
        return float(np.linalg.norm(self.rotvec_arcsec) * ARCSEC * 180.0 / math.pi)

    @property
    def nominal_is_identity(self) -> bool:
        """Return whether R_n,0 is the identity (the run was given no nominal mounting)."""
        return bool(np.max(np.abs(self.nominal - np.eye(3))) < 1e-9)


@dataclass(frozen=True)
class Alternative:
    """
    The χ-fixed estimate a flagged bias jump brought into the file (its ``alternative`` section).

    Attributes
    ----------
    reason : str
        Why it was made (the flagged jumps and what they mean).
    chi_arcsec, chi_sigma_arcsec : float
        The attested χ it holds and its 1σ [arcsec].
    parameters : list of ParameterRow
        Its estimate in the file's order, with the face-2 bias jumps ``jump2_b_*`` [μg].
    chi2, dof : float
        Its residual χ² and degrees of freedom.
    status : str
        ``accepted`` or ``not_accepted`` by its own checks; ``reasons`` the failed ones.
    """

    reason: str
    chi_arcsec: float
    chi_sigma_arcsec: float
    parameters: list[ParameterRow]
    chi2: float
    dof: float
    status: str
    reasons: list[str]


def alternative_of(cal: Calibration) -> Alternative | None:
    """Return the file's χ-fixed alternative (None without one; the reader checked its form)."""
    alt = cal.sections.get('alternative')
    if alt is None:
        return None
    return Alternative(reason=alt['reason'], chi_arcsec=float(alt['options']['chi_arcsec']),
                       chi_sigma_arcsec=float(alt['options']['chi_sigma_arcsec']),
                       parameters=[ParameterRow(n, float(e['value']), float(e['sigma']),
                                                e['unit']) for n, e in alt['parameters'].items()],
                       chi2=float(alt['chi2']), dof=float(alt['dof']),
                       status=alt['verdict']['status'], reasons=list(alt['verdict']['reasons']))


def mounting_of(cal: Calibration) -> Mounting | None:
    """Return the mounting of a calibration file (None when it lacks any of e_x, e_y, e_z)."""
    if any(n not in cal.values for n in MOUNTING):
        return None
    C = np.array(cal.C_stand_block, dtype=float)
    e = np.array([cal.values[n] for n in MOUNTING])
    return Mounting(C=C, rotvec_arcsec=log_so3(C) / ARCSEC, nominal=C @ exp_so3(e * ARCSEC).T,
                    e_arcsec=e, sigma_arcsec=np.array([cal.sigmas[n] for n in MOUNTING]))


@dataclass
class ReportData:
    """
    Everything a report shows, in reporting units (μg, ppm, arcsec, μg/g²).

    Attributes
    ----------
    parameters : list of ParameterRow
        The estimated parameters in the order of the calibration file.
    C_stand_block : numpy.ndarray
        (3, 3) C_{O<-O_k}, the block frame to the stand frame.
    mounting : Mounting or None
        The same rotation as angles, with the nominal the file's e_* refer to.
    iterations : list of dict
        Per iteration: ``iteration``, ``max_step_over_sigma``, ``chi2``.
    chi2, dof : float or None
        Residual χ² and its degrees of freedom.
    chi2_verdict : dict
        The file's χ² test: ``p``, ``limit`` (99 %), ``ok`` ({} when the file has none).
    residuals : list of dict
        Per dwell: ``face`` (1 or 2), ``phi_deg`` and ``ug`` (3 floats, x y z).
    consistency : dict
        Redundant-pair and bias-jump z-scores by name (dimensionless).
    diagnostics : dict
        The file's ``bias_jump``, ``harmonics``, ``notes`` and ``control_test`` entries.
    control_limit_ug : float
        Control-test limit per horizontal channel [μg].
    checks : dict of str to bool
        The pipeline's acceptance checks by label (``accuracy.checks``).
    failed : list of str
        The labels of the failed checks (``accuracy.failed``).
    overall : bool or None
        The pipeline's verdict (``accuracy.passed``), None when the file has none.
    envelope : dict
        Cap half-angle in deg (10, 45) → {'max_ug': [x, y, z], 'rms_ug': [x, y, z]}.
    envelope_targets : dict
        Cap → the target the file states [μg]; ``envelope_passed``: cap → its verdict.
    control_test : list of dict
        Per control tilt: ``face``, ``phi_deg``, ``ug`` (3 floats) — residual after calibration.
    truth : Truth or None
        The simulated truth.
    truth_control : list of dict
        Noise-free control test against the truth (:func:`control_test_from_truth`).
    info : dict
        Provenance and run description shown in the header (plain strings and numbers).
    alternative : Alternative or None
        The χ-fixed estimate made because a bias jump was flagged (`alternative_of`).
    missing : list of str
        Sections the source did not carry.
    """

    parameters: list[ParameterRow]
    C_stand_block: np.ndarray
    mounting: Mounting | None = None
    iterations: list[dict] = field(default_factory=list)
    chi2: float | None = None
    dof: float | None = None
    chi2_verdict: dict[str, Any] = field(default_factory=dict)
    residuals: list[dict] = field(default_factory=list)
    consistency: dict[str, float] = field(default_factory=dict)
    diagnostics: dict[str, Any] = field(default_factory=dict)
    control_limit_ug: float = CONTROL_LIMIT_UG
    checks: dict[str, bool] = field(default_factory=dict)
    failed: list[str] = field(default_factory=list)
    overall: bool | None = None
    envelope: dict[int, dict[str, list[float]]] = field(default_factory=dict)
    envelope_targets: dict[int, float] = field(default_factory=dict)
    envelope_passed: dict[int, bool] = field(default_factory=dict)
    control_test: list[dict] = field(default_factory=list)
    truth: Truth | None = None
    truth_control: list[dict] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)
    alternative: Alternative | None = None
    missing: list[str] = field(default_factory=list)

    def parameter(self, name: str) -> ParameterRow:
        """Return the row of ``name``; ReportError if the calibration has no such parameter."""
        for row in self.parameters:
            if row.name == name:
                return row
        raise ReportError(f'parameter {name!r} is not in the calibration')


def _number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ReportError(f'{key}: expected a number, got {value!r}')
    if not math.isfinite(float(value)):
        raise ReportError(f'{key}: not finite ({value!r})')
    return float(value)


def _vector3(value: Any, key: str) -> list[float]:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ReportError(f'{key}: expected 3 numbers, got {value!r}')
    return [_number(v, f'{key}[{i}]') for i, v in enumerate(value)]


def _cap(key: Any, where: str) -> int:
    digits = ''.join(ch for ch in str(key) if ch.isdigit())
    if not digits:
        raise ReportError(f'{where}.{key}: expected cap_<deg>')
    return int(digits)


def _parse_iterations(raw: Any) -> list[dict]:
    if not isinstance(raw, list):
        raise ReportError(f'diagnostics.iterations: expected a list, got {raw!r}')
    out = []
    for i, item in enumerate(raw):
        key = f'diagnostics.iterations[{i}]'
        if not isinstance(item, dict):
            raise ReportError(f'{key}: expected a mapping, got {item!r}')
        out.append({'iteration': int(_number(item.get('iteration', i + 1), f'{key}.iteration')),
                    'max_step_over_sigma': _number(item.get('max_step_over_sigma'),
                                                   f'{key}.max_step_over_sigma'),
                    'chi2': _number(item.get('chi2'), f'{key}.chi2')})
    return out


def _parse_residuals(raw: Any, key: str) -> list[dict]:
    if not isinstance(raw, list):
        raise ReportError(f'{key}: expected a list of dwells, got {raw!r}')
    out = []
    for i, item in enumerate(raw):
        if not isinstance(item, dict):
            raise ReportError(f'{key}[{i}]: expected a mapping, got {item!r}')
        face = item.get('face')
        if face not in (1, 2):
            raise ReportError(f'{key}[{i}].face: expected 1 or 2, got {face!r}')
        if 'ug' in item:
            ug = _vector3(item['ug'], f'{key}[{i}].ug')
        else:
            ug = [_number(item.get(c), f'{key}[{i}].{c}') for c in CHANNELS]
        out.append({'face': face, 'phi_deg': _number(item.get('phi_deg'), f'{key}[{i}].phi_deg'),
                    'ug': ug})
    return out


def _parse_envelope(raw: Any) -> dict[int, dict[str, list[float]]]:
    if not isinstance(raw, dict):
        raise ReportError(f'envelope: expected a mapping, got {raw!r}')
    out = {}
    for cap_key, entry in raw.items():
        if not isinstance(entry, dict):
            raise ReportError(f'envelope.{cap_key}: expected cap_<deg>: {{max_ug, rms_ug}}')
        out[_cap(cap_key, 'envelope')] = {k: _vector3(entry.get(k), f'envelope.{cap_key}.{k}')
                                          for k in ('max_ug', 'rms_ug')}
    return out


def _read_diagnostics(data: ReportData, diag: Mapping[str, Any]) -> None:
    if 'iterations' in diag:
        data.iterations = _parse_iterations(diag['iterations'])
    else:
        data.missing.append('convergence per iteration (diagnostics.iterations)')
    if 'chi2' in diag and 'dof' in diag:
        data.chi2 = _number(diag['chi2'], 'diagnostics.chi2')
        data.dof = _number(diag['dof'], 'diagnostics.dof')
        if all(k in diag for k in ('p_value', 'chi2_limit_99', 'chi2_ok')):
            data.chi2_verdict = {'p': _number(diag['p_value'], 'diagnostics.p_value'),
                                 'limit': _number(diag['chi2_limit_99'],
                                                  'diagnostics.chi2_limit_99'),
                                 'ok': bool(diag['chi2_ok'])}
    else:
        data.missing.append('χ² and degrees of freedom (diagnostics.chi2, diagnostics.dof)')
    consistency = diag.get('consistency')
    if isinstance(consistency, dict):
        data.consistency = {str(k): _number(v, f'diagnostics.consistency.{k}')
                            for k, v in consistency.items()}
    else:
        data.missing.append('redundant-pair and bias-jump tests (diagnostics.consistency)')
    data.diagnostics = {k: diag[k] for k in ('redundant_pairs', 'bias_jump', 'harmonics',
                                             'notes', 'control_test') if k in diag}
    control = diag.get('control_test')
    if isinstance(control, dict) and 'limit_ug' in control:
        data.control_limit_ug = _number(control['limit_ug'], 'diagnostics.control_test.limit_ug')


def _read_accuracy(data: ReportData, accuracy: Any) -> None:
    if not isinstance(accuracy, dict):
        data.missing.append('the pipeline verdict (accuracy)')
        return
    requirements = accuracy.get('requirements') or {}
    data.parameters = [
        ParameterRow(r.name, r.value, r.sigma, r.unit,
                     requirement=_number(requirements[r.name]['requirement'],
                                         f'accuracy.requirements.{r.name}.requirement'),
                     passed=bool(requirements[r.name]['passed']))
        if isinstance(requirements.get(r.name), dict) else r for r in data.parameters]
    data.envelope_targets = {_cap(k, 'accuracy.envelope_targets_ug'):
                             _number(v, f'accuracy.envelope_targets_ug.{k}')
                             for k, v in (accuracy.get('envelope_targets_ug') or {}).items()}
    data.envelope_passed = {_cap(k, 'accuracy.envelope_passed'): bool(v)
                            for k, v in (accuracy.get('envelope_passed') or {}).items()}
    checks = accuracy.get('checks') or {}
    data.checks = {str(k): bool(v) for k, v in checks.items()}
    data.failed = [str(k) for k in accuracy.get('failed') or []]
    if isinstance(accuracy.get('passed'), bool):
        data.overall = accuracy['passed']


def load_calibration(source: str | Path) -> Calibration:
    """Read a calibration file (path or text) with the strict reader of ``calfile``."""
    try:
        return read_calibration(source)
    except CalibrationFileError as exc:
        raise ReportError(f'calibration: {exc}') from None
    except OSError as exc:
        raise ReportError(f'calibration: cannot read {source}: {exc.strerror}') from None


def _told_stand(section: Any) -> Stand:
    if not isinstance(section, dict):
        raise ReportError(f'stand: expected a mapping of the stand quantities, got {section!r}')
    chi = section.get('chi')
    known_chi = chi.get('known_arcsec') if isinstance(chi, dict) else None
    try:
        return Stand.from_report(gamma_deg=section['gamma_deg'],
                                 delta_arcsec=section['delta_arcsec'],
                                 level_arcsec=tuple(section['level_arcsec']),
                                 g_local_mps2=section['g_local_mps2'],
                                 chi_arcsec=None if known_chi is None else float(known_chi))
    except KeyError as exc:
        raise ReportError(f'stand: missing {exc.args[0]}') from None
    except (TypeError, ValueError) as exc:
        raise ReportError(f'stand: {exc}') from None


def control_test_from_truth(cal: Calibration, truth: Truth,
                            angles_deg: Sequence[float] = CONTROL_ANGLES_DEG) -> list[dict]:
    """
    Return the noise-free control test of a calibration against the simulated truth.

    The true block on the true stand gives the output at the control tilts of docs/method.md
    §4.8 item 5 on both faces; the calibration's model on the stand it was told (the file's
    ``stand`` section) predicts it. Their difference is what a perfect control test would show
    after this calibration: estimation error plus the error of the known stand quantities.

    Parameters
    ----------
    cal : Calibration
        The calibration file (needs its ``stand`` section).
    truth : Truth
        The virtual stand's truth (needs the 24, ``alignment.R_n`` and ``stand``).
    angles_deg : sequence of float
        Control tilts (table readings) [deg].

    Returns
    -------
    list of dict
        Per face and angle: ``face``, ``phi_deg``, ``ug`` (3 residuals, μg).

    Raises
    ------
    ReportError
        Naming what the truth or the file lacks.
    """
    try:
        true_params, true_stand = truth.true_parameters(), truth.true_stand()
    except TruthError as exc:
        raise ReportError(str(exc)) from None
    est_stand = _told_stand(cal.sections.get('stand'))
    est_params = cal.to_parameters()
    phi = np.radians(np.asarray(angles_deg, dtype=float))
    rows = []
    for face in (1, 2):
        diff = (predict(phi, face, true_params, true_stand)
                - predict(phi, face, est_params, est_stand)) / UG
        rows += [{'face': face, 'phi_deg': float(a), 'ug': [float(v) for v in d]}
                 for a, d in zip(angles_deg, diff)]
    return rows


def from_calibration(cal: Calibration, truth: Truth | None = None) -> ReportData:
    """
    Collect the report contents from a calibration file and an optional truth.

    Parameters
    ----------
    cal : Calibration
        A calibration file read by ``calfile.read_calibration`` (validated, checksummed). Read
        from its optional sections when present: ``diagnostics`` (iterations, chi2, dof, the
        χ² test, consistency, bias_jump, harmonics, notes, control_test), ``residuals``,
        ``envelope``, ``control_test``, ``accuracy`` (the verdict), ``provenance``, ``stand``,
        ``run``, ``estimator``, ``alternative``.
    truth : Truth, optional
        The simulated truth.

    Returns
    -------
    ReportData
    """
    rows = [ParameterRow(n, cal.values[n], cal.sigmas[n], cal.units[n]) for n in cal.names]
    data = ReportData(parameters=rows, C_stand_block=np.array(cal.C_stand_block, dtype=float),
                      mounting=mounting_of(cal), alternative=alternative_of(cal))
    doc = cal.sections
    raw_diag = doc.get('diagnostics')
    _read_diagnostics(data, raw_diag if isinstance(raw_diag, dict) else {})
    if doc.get('residuals') is not None:
        data.residuals = _parse_residuals(doc['residuals'], 'residuals')
    else:
        data.missing.append('residuals per dwell (residuals)')
    if doc.get('envelope') is not None:
        data.envelope = _parse_envelope(doc['envelope'])
    else:
        data.missing.append('predicted working-range accuracy (envelope)')
    if doc.get('control_test') is not None:
        data.control_test = _parse_residuals(doc['control_test'], 'control_test')
    else:
        data.missing.append('control-test tilts (control_test)')
    _read_accuracy(data, doc.get('accuracy'))
    for key in ('provenance', 'stand', 'run', 'estimator'):
        if isinstance(doc.get(key), dict):
            data.info[key] = doc[key]
    if truth is not None:
        data.truth = truth
        try:
            data.truth_control = control_test_from_truth(cal, truth)
        except ReportError as exc:
            data.missing.append(f'control test against the truth ({exc})')
    return data


def mounting_error_arcsec(C_est: np.ndarray, C_true: np.ndarray) -> np.ndarray:
    """
    Return δe = Log(C_trueᵀ C_est) [arcsec]: the estimate's error as a right perturbation.

    Parameters
    ----------
    C_est, C_true : numpy.ndarray
        (3, 3) estimated and true C_stand_block = R_n Exp(e).

    Returns
    -------
    numpy.ndarray
        (3,) rotation vector taking the true block frame to the estimated one [arcsec].
    """
    return log_so3(C_true.T @ C_est) / ARCSEC


def truth_rows(data: ReportData) -> list[tuple[str, float, float, float, float]]:
    """
    Return (name, estimate, truth, sigma, z) for each parameter with a truth value.

    With a true alignment matrix the mounting e_x, e_y, e_z is compared through the matrices, as
    the small correction about the estimate (the nominal re-based on it, docs/method.md §4.6):
    estimate 0, truth −δe with δe from :func:`mounting_error_arcsec`, z = δe/σ.
    """
    if data.truth is None:
        return []
    delta = None
    if data.truth.C_stand_block is not None:
        delta = dict(zip(MOUNTING,
                         mounting_error_arcsec(data.C_stand_block, data.truth.C_stand_block)))
    rows = []
    for row in data.parameters:
        value = row.value
        if delta is not None and row.name in delta:
            value, true = 0.0, -float(delta[row.name])
        elif row.name in data.truth.parameters:
            true = data.truth.parameters[row.name]
        else:
            continue
        z = (value - true) / row.sigma if row.sigma > 0 else math.inf
        rows.append((row.name, value, true, row.sigma, z))
    return rows
