"""Calibration report: a self-contained ``report.html`` and its Markdown twin.

The report is made from a calibration file (``bacal-calibration/1``, ARCHITECTURE.md §4.3) and,
for the virtual stand, the simulated truth. It shows the parameters with 1σ and pass/fail against
the requirements of METHOD.md §5.4, the alignment matrix, the residuals per dwell, channel and
face (the thesis's Fig. 3), the convergence per iteration, χ² and the consistency tests, the
predicted working-range accuracy, the control-test tilts and the estimate against the truth in σ
units. Figures are drawn with matplotlib's Agg canvas (no pyplot, no display) and embedded as PNG
data URIs, so the HTML file is one file that opens anywhere.

Sections the calibration file does not carry are listed as missing in the report, never filled
in: the report says what it could not check.
"""

import base64
from dataclasses import dataclass, field
import html
import io
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator
import numpy as np
import yaml

from bacal_core.files.calfile import Calibration, CalibrationFileError, read_calibration
from bacal_core.geometry import log_so3
from bacal_core.method.diagnostics import CONTROL_ANGLES_DEG
from bacal_core.model import Parameters, predict, Stand
from bacal_core.pipeline import ENVELOPE_TARGETS_UG, REQUIREMENTS
from bacal_core.units import ARCSEC, PARAMETER_NAMES, UG

#: Control-test limit of METHOD.md §4.8 item 5 when the file does not state its own: 1″·g₀, μg.
CONTROL_LIMIT_UG = ARCSEC / UG

#: Truth comparison: |estimate − truth| / σ above this is flagged.
TRUTH_FLAG_SIGMA = 3.0

CHANNELS = ('x', 'y', 'z')
FACE_COLOURS = {1: '#1f77b4', 2: '#d62728'}


class ReportError(ValueError):
    """A calibration or truth document cannot be reported on; the message names the key."""


@dataclass(frozen=True)
class ParameterRow:
    """One estimated parameter in reporting units."""

    name: str
    value: float
    sigma: float
    unit: str

    @property
    def requirement(self) -> float | None:
        """1σ requirement of METHOD.md §5.4 in the same unit, or None where it sets none."""
        return REQUIREMENTS.get(self.name)

    @property
    def passed(self) -> bool | None:
        """Whether σ meets the requirement (None where there is no requirement)."""
        req = self.requirement
        return None if req is None else bool(self.sigma <= req)


@dataclass
class ReportData:
    """Everything a report shows, in reporting units (μg, ppm, arcsec, μg/g²).

    Attributes
    ----------
    parameters : list of ParameterRow
        The estimated parameters in the order of the calibration file.
    C_stand_block : numpy.ndarray, shape (3, 3)
        C_{O<-O_k}, the block frame to the stand frame.
    iterations : list of dict
        Per iteration: ``iteration``, ``max_step_over_sigma``, ``chi2``.
    chi2, dof : float or None
        Residual χ² and its degrees of freedom.
    residuals : list of dict
        Per dwell: ``face`` (1 or 2), ``phi_deg`` and ``ug`` (3 floats, x y z).
    consistency : dict
        Redundant-pair and bias-jump z-scores by name (dimensionless).
    envelope : dict
        Cap half-angle in deg (10, 45) → {'max_ug': [x, y, z], 'rms_ug': [x, y, z]}.
    control_test : list of dict
        Per control tilt: ``face``, ``phi_deg``, ``ug`` (3 floats) — residual after calibration.
    truth : dict or None
        Parameter name → simulated truth in reporting units.
    truth_C : numpy.ndarray or None
        (3, 3) true C_stand_block, when the truth carries it: e_* are then compared through
        the matrices, whatever nominal orientation each side's e_* refer to.
    info : dict
        Provenance and run description shown in the header (plain strings and numbers).
    missing : list of str
        Sections the source did not carry.
    overall : bool or None
        The pipeline's overall verdict (``accuracy.passed``), None when the file has none.
    truth_control : list of dict
        Noise-free control test against the truth (:func:`control_test_from_truth`).
    """

    parameters: list[ParameterRow]
    C_stand_block: np.ndarray
    iterations: list[dict] = field(default_factory=list)
    chi2: float | None = None
    dof: float | None = None
    residuals: list[dict] = field(default_factory=list)
    consistency: dict[str, float] = field(default_factory=dict)
    chi2_verdict: dict[str, Any] = field(default_factory=dict)
    diagnostics: dict[str, Any] = field(default_factory=dict)
    control_limit_ug: float = CONTROL_LIMIT_UG
    overall: bool | None = None
    truth_control: list[dict] = field(default_factory=list)
    envelope: dict[int, dict[str, list[float]]] = field(default_factory=dict)
    control_test: list[dict] = field(default_factory=list)
    truth: dict[str, float] | None = None
    truth_C: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)
    missing: list[str] = field(default_factory=list)

    def parameter(self, name: str) -> ParameterRow:
        """Return the row of ``name``; ReportError if the calibration has no such parameter."""
        for row in self.parameters:
            if row.name == name:
                return row
        raise ReportError(f'parameter {name!r} is not in the calibration')


def load_yaml(text_or_path: str | Path, what: str) -> dict:
    """Read a YAML mapping from text or a file path; ReportError naming ``what`` otherwise."""
    if isinstance(text_or_path, Path) or (isinstance(text_or_path, str)
                                          and '\n' not in text_or_path
                                          and Path(text_or_path).is_file()):
        path = Path(text_or_path)
        try:
            text = path.read_text()
        except OSError as exc:
            raise ReportError(f'{what}: cannot read {path}: {exc.strerror}') from exc
    else:
        text = str(text_or_path)
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ReportError(f'{what}: not valid YAML: {exc}') from exc
    if not isinstance(doc, dict):
        raise ReportError(f'{what}: expected a YAML mapping, got {type(doc).__name__}')
    return doc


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


def parse_truth(doc: Mapping) -> dict[str, float]:
    """Read a truth document: ``parameters`` (or the top level) name → value or {value}."""
    source = doc.get('parameters', doc)
    if not isinstance(source, dict):
        raise ReportError(f'truth parameters: expected a mapping, got {source!r}')
    truth = {}
    for name, entry in source.items():
        if isinstance(entry, dict):
            if 'value' not in entry:
                continue
            entry = entry['value']
        if isinstance(entry, bool) or not isinstance(entry, (int, float)):
            continue
        truth[str(name)] = _number(entry, f'truth.{name}')
    if not truth:
        raise ReportError('truth: no numeric parameter values found')
    return truth


def parse_truth_alignment(doc: Mapping) -> np.ndarray | None:
    """Return the truth's ``alignment.C_stand_block`` as (3, 3), or None when it has none."""
    alignment = doc.get('alignment')
    if not isinstance(alignment, dict) or 'C_stand_block' not in alignment:
        return None
    raw = alignment['C_stand_block']
    if not isinstance(raw, list) or len(raw) != 3:
        raise ReportError(f'truth.alignment.C_stand_block: expected 3 rows, got {raw!r}')
    C = np.array([_vector3(r, f'truth.alignment.C_stand_block[{i}]') for i, r in enumerate(raw)])
    err = float(np.max(np.abs(C.T @ C - np.eye(3))))
    if err > 1e-8:
        raise ReportError(f'truth.alignment.C_stand_block: not orthonormal (max |CᵀC − I| = '
                          f'{err:.3g})')
    return C


def _section_number(doc: Mapping, key: str, name: str) -> float | None:
    section = doc.get(key)
    if not isinstance(section, dict) or name not in section:
        return None
    return _number(section[name], f'diagnostics.{key}.{name}')


def _parse_iterations(raw: Any) -> list[dict]:
    if not isinstance(raw, list):
        raise ReportError(f'diagnostics.iterations: expected a list, got {raw!r}')
    out = []
    for i, item in enumerate(raw):
        if not isinstance(item, dict):
            raise ReportError(f'diagnostics.iterations[{i}]: expected a mapping, got {item!r}')
        out.append({'iteration': int(_number(item.get('iteration', i + 1),
                                             f'diagnostics.iterations[{i}].iteration')),
                    'max_step_over_sigma': _number(item.get('max_step_over_sigma'),
                                                   f'diagnostics.iterations[{i}]'
                                                   '.max_step_over_sigma'),
                    'chi2': _number(item.get('chi2'), f'diagnostics.iterations[{i}].chi2')})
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
        digits = ''.join(ch for ch in str(cap_key) if ch.isdigit())
        if not digits or not isinstance(entry, dict):
            raise ReportError(f'envelope.{cap_key}: expected cap_<deg>: {{max_ug, rms_ug}}')
        out[int(digits)] = {k: _vector3(entry.get(k), f'envelope.{cap_key}.{k}')
                            for k in ('max_ug', 'rms_ug')}
    return out


def load_calibration(source: str | Path) -> Calibration:
    """Read a calibration file (path or text) with the strict reader of ``calfile``."""
    try:
        return read_calibration(source)
    except CalibrationFileError as exc:
        raise ReportError(f'calibration: {exc}') from None
    except OSError as exc:
        raise ReportError(f'calibration: cannot read {source}: {exc.strerror}') from None


def _stand(section: Any, where: str, chi_arcsec: float | None = None) -> Stand:
    if not isinstance(section, dict):
        raise ReportError(f'{where}: expected a mapping of the stand quantities, got {section!r}')
    try:
        return Stand.from_report(gamma_deg=section['gamma_deg'],
                                 delta_arcsec=section['delta_arcsec'],
                                 level_arcsec=tuple(section['level_arcsec']),
                                 g_local_mps2=section['g_local_mps2'], chi_arcsec=chi_arcsec)
    except KeyError as exc:
        raise ReportError(f'{where}: missing {exc.args[0]}') from None
    except (TypeError, ValueError) as exc:
        raise ReportError(f'{where}: {exc}') from None


def control_test_from_truth(cal: Calibration, truth: Mapping,
                            angles_deg: Sequence[float] = CONTROL_ANGLES_DEG) -> list[dict]:
    """Return the noise-free control test of a calibration against the simulated truth.

    The true block on the true stand (truth ``parameters``, ``alignment.R_n``, ``stand``) gives
    the output at the control tilts of METHOD.md §4.8 item 5 on both faces; the calibration's
    model on the stand it was told (``stand`` section of the file) predicts it. Their difference
    is what a perfect control test would show after this calibration: estimation error plus
    the error of the known stand quantities, without noise.

    Parameters
    ----------
    cal : Calibration
        The calibration file (needs its ``stand`` section).
    truth : mapping
        The virtual stand's truth document.
    angles_deg : sequence of float
        Control tilts (table readings) [deg].

    Returns
    -------
    list of dict
        Per face and angle: ``face``, ``phi_deg``, ``ug`` (3 residuals, μg).
    """
    values = parse_truth(truth)
    missing = [n for n in PARAMETER_NAMES if n not in values]
    if missing:
        raise ReportError(f'truth.parameters: missing {", ".join(missing)}')
    alignment = truth.get('alignment')
    if not isinstance(alignment, dict) or 'R_n' not in alignment:
        raise ReportError('truth.alignment.R_n: missing (the nominal mounting of the truth)')
    R_n = np.array([_vector3(r, f'truth.alignment.R_n[{i}]')
                    for i, r in enumerate(alignment['R_n'])])
    true_params = Parameters.from_report({n: values[n] for n in PARAMETER_NAMES}, R_n=R_n)
    true_stand = _stand(truth.get('stand'), 'truth.stand')
    told = cal.sections.get('stand')
    chi = told.get('chi') if isinstance(told, dict) else None
    known_chi = chi.get('known_arcsec') if isinstance(chi, dict) else None
    est_stand = _stand(told, 'stand', None if known_chi is None else float(known_chi))
    est_params = cal.to_parameters()
    phi = np.radians(np.asarray(angles_deg, dtype=float))
    rows = []
    for face in (1, 2):
        diff = (predict(phi, face, true_params, true_stand)
                - predict(phi, face, est_params, est_stand)) / UG
        rows += [{'face': face, 'phi_deg': float(a), 'ug': [float(v) for v in d]}
                 for a, d in zip(angles_deg, diff)]
    return rows


def from_calibration(cal: Calibration, truth: Mapping | None = None) -> ReportData:
    """Collect the report contents from a calibration file and an optional truth.

    Parameters
    ----------
    cal : Calibration
        A calibration file read by ``calfile.read_calibration`` (validated, checksummed).
        Read from its optional sections when present: ``diagnostics.iterations``,
        ``diagnostics.chi2``/``dof``, ``diagnostics.consistency`` (name → z-score),
        ``residuals`` (list of {face, phi_deg, ug: [x, y, z]}), ``envelope`` (cap_10deg,
        cap_45deg: {max_ug, rms_ug}), ``control_test`` (list like ``residuals``),
        ``provenance``, ``stand``, ``run``.
    truth : mapping, optional
        Simulated truth (see :func:`parse_truth`).

    Returns
    -------
    ReportData
    """
    rows = [ParameterRow(n, cal.values[n], cal.sigmas[n], cal.units[n]) for n in cal.names]
    data = ReportData(parameters=rows, C_stand_block=np.array(cal.C_stand_block, dtype=float))
    doc = cal.sections
    raw_diag = doc.get('diagnostics')
    diag: dict = raw_diag if isinstance(raw_diag, dict) else {}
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
    if doc.get('residuals') is not None:
        data.residuals = _parse_residuals(doc['residuals'], 'residuals')
    else:
        data.missing.append('residuals per dwell (residuals)')
    if doc.get('envelope') is not None:
        data.envelope = _parse_envelope(doc['envelope'])
    else:
        data.missing.append('predicted working-range accuracy (envelope)')
    data.diagnostics = {k: diag[k] for k in ('redundant_pairs', 'bias_jump', 'harmonics',
                                             'notes', 'control_test') if k in diag}
    limit = _section_number(diag, 'control_test', 'limit_ug')
    if limit is not None:
        data.control_limit_ug = limit
    if doc.get('control_test') is not None:
        data.control_test = _parse_residuals(doc['control_test'], 'control_test')
    else:
        data.missing.append('control-test tilts (control_test)')
    accuracy = doc.get('accuracy')
    if isinstance(accuracy, dict) and isinstance(accuracy.get('passed'), bool):
        data.overall = accuracy['passed']
    for key in ('provenance', 'stand', 'run'):
        if isinstance(doc.get(key), dict):
            data.info[key] = doc[key]
    if truth is not None:
        data.truth = parse_truth(truth)
        data.truth_C = parse_truth_alignment(truth)
        try:
            data.truth_control = control_test_from_truth(cal, truth)
        except ReportError as exc:
            data.missing.append(f'control test against the truth ({exc})')
    return data


# ----------------------------------------------------------------------------------- figures


def _png(fig: Figure) -> str:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format='png', dpi=110, bbox_inches='tight')
    return 'data:image/png;base64,' + base64.b64encode(buf.getvalue()).decode('ascii')


def figure_residuals(residuals: Sequence[dict], limit_ug: float = CONTROL_LIMIT_UG) -> str:
    """Draw the residuals per dwell, channel and face against the table angle (thesis Fig. 3).

    Parameters
    ----------
    residuals : sequence of dict
        Per dwell: ``face``, ``phi_deg`` [deg], ``ug`` (3,) [μg].
    limit_ug : float
        The ±1″·g band drawn for reference [μg].

    Returns
    -------
    str
        PNG data URI.
    """
    fig = Figure(figsize=(9.0, 6.5))
    axes = fig.subplots(3, 2, sharey='row', sharex='col')
    for col, (lo, hi) in enumerate(((-60.0, 60.0), (120.0, 240.0))):
        for row, channel in enumerate(CHANNELS):
            ax = axes[row][col]
            for face in (1, 2):
                pts = [(r['phi_deg'], r['ug'][row]) for r in residuals
                       if r['face'] == face and lo <= _wrap(r['phi_deg'], lo) <= hi]
                if pts:
                    phi, val = zip(*pts)
                    ax.plot([_wrap(p, lo) for p in phi], val, 'o', ms=4,
                            color=FACE_COLOURS[face], label=f'face {face}')
            ax.axhline(0.0, color='0.6', lw=0.8)
            for sign in (-1, 1):
                ax.axhline(sign * limit_ug, color='0.3', lw=0.8, ls='--')
            ax.grid(alpha=0.3)
            if col == 0:
                ax.set_ylabel(f'{channel.upper()} residual, μg')
            if row == 2:
                ax.set_xlabel('table angle φ, deg')
    axes[0][0].set_title('range 0° ± 45°')
    axes[0][1].set_title('range 180° ± 45°')
    handles, labels = axes[0][0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc='upper right')
    fig.suptitle(f'Residuals per dwell (dashed: ±{limit_ug:.2f} μg = 1″·g)')
    return _png(fig)


def _wrap(phi_deg: float, lo: float) -> float:
    return (phi_deg - lo) % 360.0 + lo


def figure_convergence(iterations: Sequence[dict]) -> str:
    """Draw max |δp|/σ and χ² per iteration on log scales; returns a PNG data URI."""
    fig = Figure(figsize=(8.0, 3.2))
    ax1, ax2 = fig.subplots(1, 2)
    it = [d['iteration'] for d in iterations]
    ax1.semilogy(it, [max(d['max_step_over_sigma'], 1e-16) for d in iterations], 'o-')
    ax1.axhline(1e-3, color='0.3', ls='--', lw=0.8)
    ax1.set_xlabel('iteration')
    ax1.set_ylabel('max |δp| / σ')
    ax1.grid(alpha=0.3)
    ax2.plot(it, [d['chi2'] for d in iterations], 's-', color='C1')
    ax2.ticklabel_format(axis='y', style='plain', useOffset=False)
    ax2.set_xlabel('iteration')
    ax2.set_ylabel('χ²')
    ax2.grid(alpha=0.3)
    for ax in (ax1, ax2):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.suptitle('Convergence (dashed: stopping threshold 10⁻³)')
    return _png(fig)


def figure_truth(names: Sequence[str], z: Sequence[float]) -> str:
    """Draw (estimate − truth)/σ per parameter with the ±3σ band; returns a PNG data URI."""
    fig = Figure(figsize=(9.0, 3.4))
    ax = fig.subplots()
    pos = np.arange(len(names))
    colours = ['C3' if abs(v) > TRUTH_FLAG_SIGMA else 'C0' for v in z]
    ax.bar(pos, z, color=colours)
    for sign in (-1, 1):
        ax.axhline(sign * TRUTH_FLAG_SIGMA, color='0.3', ls='--', lw=0.8)
    ax.set_xticks(pos)
    ax.set_xticklabels(names, rotation=70, fontsize=8)
    ax.set_ylabel('(estimate − truth) / σ')
    ax.grid(alpha=0.3, axis='y')
    fig.suptitle('Estimate against the simulated truth')
    return _png(fig)


def figure_control(control: Sequence[dict], limit_ug: float = CONTROL_LIMIT_UG) -> str:
    """Draw the control-test residuals per tilt and channel; returns a PNG data URI."""
    fig = Figure(figsize=(8.0, 3.2))
    axes = fig.subplots(1, 3, sharey=True)
    for row, channel in enumerate(CHANNELS):
        ax = axes[row]
        for face in (1, 2):
            pts = [(r['phi_deg'], r['ug'][row]) for r in control if r['face'] == face]
            if pts:
                phi, val = zip(*pts)
                ax.plot(phi, val, 'o', color=FACE_COLOURS[face], label=f'face {face}')
        for sign in (-1, 1):
            ax.axhline(sign * limit_ug, color='0.3', ls='--', lw=0.8)
        ax.set_title(channel.upper())
        ax.set_xlabel('φ, deg')
        ax.grid(alpha=0.3)
    axes[0].set_ylabel('residual, μg')
    axes[0].legend(fontsize=8)
    fig.suptitle(f'Control test after calibration (dashed: ±{limit_ug:.2f} μg)', y=1.04)
    return _png(fig)


# ----------------------------------------------------------------------------------- tables


@dataclass
class Section:
    """One report section: a title and its blocks (paragraph, table, figure) in order."""

    title: str
    blocks: list[tuple[str, Any]] = field(default_factory=list)

    def para(self, text: str) -> None:
        """Append a paragraph."""
        self.blocks.append(('p', text))

    def table(self, header: list[str], rows: list[list[str]]) -> None:
        """Append a table: header cells and rows of cells (plain text)."""
        self.blocks.append(('table', (header, rows)))

    def figure(self, caption: str, uri: str) -> None:
        """Append a figure given as a data URI."""
        self.blocks.append(('figure', (caption, uri)))

    @property
    def tables(self) -> list[tuple[list[str], list[list[str]]]]:
        """Return the tables of the section in order."""
        return [b for kind, b in self.blocks if kind == 'table']

    @property
    def figures(self) -> list[tuple[str, str]]:
        """Return the section's figures in order, each as (caption, data URI)."""
        return [b for kind, b in self.blocks if kind == 'figure']


def _fmt(value: float, digits: int = 3) -> str:
    if value == 0.0:
        return '0'
    if abs(value) >= 1e5 or abs(value) < 1e-3:
        return f'{value:.{digits}e}'
    return f'{value:.{digits}f}'


def _verdict(ok: bool | None) -> str:
    return '—' if ok is None else ('PASS' if ok else 'FAIL')


def chi2_test(chi2: float, dof: float, level: float = 0.99) -> tuple[float, float, bool]:
    """Return (p-value, the χ² quantile at ``level``, whether χ² is below it)."""
    from scipy.stats import chi2 as chi2_dist
    if dof <= 0:
        raise ReportError(f'dof: must be positive, got {dof!r}')
    quantile = float(chi2_dist.ppf(level, dof))
    return float(chi2_dist.sf(chi2, dof)), quantile, bool(chi2 <= quantile)


def mounting_error_arcsec(C_est: np.ndarray, C_true: np.ndarray) -> np.ndarray:
    """Return δe = Log(C_trueᵀ C_est) [arcsec]: the estimate's error as a right perturbation.

    Parameters
    ----------
    C_est, C_true : numpy.ndarray, shape (3, 3)
        Estimated and true C_stand_block = R_n Exp(e).

    Returns
    -------
    numpy.ndarray, shape (3,)
        The rotation vector taking the true block frame to the estimated one [arcsec].
    """
    return log_so3(C_true.T @ C_est) / ARCSEC


def chi2_verdict(data: ReportData) -> tuple[float, float, bool]:
    """Return (p-value, 99% limit, passed): the file's own verdict, else :func:`chi2_test`."""
    assert data.chi2 is not None and data.dof is not None
    if data.chi2_verdict:
        v = data.chi2_verdict
        return v['p'], v['limit'], v['ok']
    return chi2_test(data.chi2, data.dof)


def truth_rows(data: ReportData) -> list[tuple[str, float, float, float, float]]:
    """Return (name, estimate, truth, sigma, z) for each parameter with a truth value.

    With a true alignment matrix the mounting angles e_x, e_y, e_z are compared through the
    matrices: z = δe/σ with δe from :func:`mounting_error_arcsec`, and the truth shown is
    e − δe, the true mounting on the estimate's own nominal orientation.
    """
    if data.truth is None:
        return []
    delta = None
    if data.truth_C is not None:
        delta = dict(zip(('e_x', 'e_y', 'e_z'),
                         mounting_error_arcsec(data.C_stand_block, data.truth_C)))
    rows = []
    for row in data.parameters:
        if delta is not None and row.name in delta:
            true = row.value - float(delta[row.name])
        elif row.name in data.truth:
            true = data.truth[row.name]
        else:
            continue
        z = (row.value - true) / row.sigma if row.sigma > 0 else math.inf
        rows.append((row.name, row.value, true, row.sigma, z))
    return rows


def failed_checks(data: ReportData) -> list[str]:
    """Return the names of every failed check: requirements, χ², consistency, envelope."""
    failed = [f'{r.name} σ' for r in data.parameters if r.passed is False]
    if data.chi2 is not None and data.dof is not None and not chi2_verdict(data)[2]:
        failed.append('χ²')
    failed += [k for k, z in data.consistency.items() if abs(z) > 3.0]
    for cap, entry in sorted(data.envelope.items()):
        target = ENVELOPE_TARGETS_UG.get(float(cap))
        if target is not None and any(v > target for v in entry['max_ug'][:2]):
            failed.append(f'±{cap}° cap')
    if any(not all(abs(v) <= data.control_limit_ug for v in r['ug'][:2])
           for r in data.control_test):
        failed.append('control test')
    return failed


def summary_line(data: ReportData) -> str:
    """Return the one-line verdict of the report (also printed by the demo and the run)."""
    failed = failed_checks(data)
    if data.overall is not None:
        verdict = 'PASS' if data.overall else 'FAIL'
    else:
        verdict = 'FAIL' if failed else 'PASS'
    if failed:
        text = f'verdict {verdict}: failed {", ".join(failed)}'
    elif data.overall is False:
        text = f'verdict {verdict}: the calibration file says accuracy.passed = false'
    else:
        text = f'verdict {verdict}: every check passed'
    z_rows = truth_rows(data)
    if z_rows:
        worst = max(z_rows, key=lambda r: abs(r[4]))
        text += f'; largest deviation from the truth {worst[0]} {worst[4]:+.2f}σ'
    if data.missing:
        text += f'; {len(data.missing)} section(s) not available'
    return text


def build_sections(data: ReportData) -> list[Section]:
    """Lay out the report: every section with its tables and figures."""
    sections = []

    summary = Section('Summary')
    summary.para(summary_line(data))
    fails = [r.name for r in data.parameters if r.passed is False]
    summary.para(
        f'{len(data.parameters)} parameters; '
        + (f'{len(fails)} do not meet the METHOD.md §5.4 requirement: {", ".join(fails)}.'
           if fails else 'every parameter with a requirement meets it (1σ).'))
    if data.chi2 is not None and data.dof is not None:
        p, q, ok = chi2_verdict(data)
        summary.para(f'χ² = {data.chi2:.2f} for {data.dof:g} degrees of freedom '
                     f'(99% limit {q:.1f}, p = {p:.3f}): {_verdict(ok)}.')
    z_rows = truth_rows(data)
    if z_rows:
        worst = max(z_rows, key=lambda r: abs(r[4]))
        summary.para(f'Against the simulated truth the largest deviation is '
                     f'{worst[0]} at {worst[4]:+.2f}σ.')
    for key, value in data.info.items():
        summary.table(['key', 'value'],
                      [[f'{key}.{k}', _plain(v)]
                       for k, v in _flatten(value).items()])
    sections.append(summary)

    params = Section('Calibrated parameters')
    params.para('σ is the 1σ uncertainty of the calibration file (noise plus the '
                'consider terms of METHOD.md §6.2 where their priors are given); '
                'pass means σ ≤ the requirement of METHOD.md §5.4.')
    params.table(['parameter', 'value', '1σ', 'unit', 'requirement (1σ)', 'verdict'],
                 [[r.name, _fmt(r.value), _fmt(r.sigma), r.unit,
                   '—' if r.requirement is None else f'≤ {r.requirement:g}',
                   _verdict(r.passed)] for r in data.parameters])
    sections.append(params)

    align = Section('Alignment matrix C_stand_block = C_{O←O_k}')
    align.para('v_stand = C v_block (METHOD.md §3.3, §8). The INS applies '
               'f^G = C_{G←O} C A⁻¹ u (METHOD.md §8.2).')
    align.table(['', 'x_block', 'y_block', 'z_block'],
                [[f'{a}_stand'] + [f'{v:+.9f}' for v in data.C_stand_block[i]]
                 for i, a in enumerate(CHANNELS)])
    angle = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(data.C_stand_block) - 1) / 2))))
    align.para(f'Total rotation from the identity: {angle:.6f}°.')
    sections.append(align)

    res = Section('Residuals per dwell, channel and face')
    if data.residuals:
        arr = np.array([r['ug'] for r in data.residuals])
        rows = []
        for face in (1, 2):
            sel = np.array([r['face'] == face for r in data.residuals])
            if sel.any():
                rms = np.sqrt(np.mean(arr[sel] ** 2, axis=0))
                peak = np.max(np.abs(arr[sel]), axis=0)
                rows.append([str(face), str(int(sel.sum()))]
                            + [f'{v:.3f}' for v in rms] + [f'{v:.3f}' for v in peak])
        res.table(['face', 'dwells', 'RMS x', 'RMS y', 'RMS z', 'max x', 'max y',
                   'max z'], rows)
        res.figure('Residuals y − h(p̂) per dwell, μg',
                   figure_residuals(data.residuals, data.control_limit_ug))
    sections.append(res)

    conv = Section('Convergence')
    if data.iterations:
        conv.table(['iteration', 'max |δp|/σ', 'χ²'],
                   [[str(d['iteration']), _fmt(d['max_step_over_sigma']),
                     f"{d['chi2']:.3f}"] for d in data.iterations])
        conv.figure('Convergence per iteration', figure_convergence(data.iterations))
    sections.append(conv)

    cons = Section('χ² and consistency tests')
    if data.chi2 is not None and data.dof is not None:
        p, q, ok = chi2_verdict(data)
        cons.table(['test', 'value', 'limit', 'verdict'],
                   [['χ² / dof', f'{data.chi2:.2f} / {data.dof:g}', f'≤ {q:.2f} (99%)',
                     _verdict(ok)]])
    if data.consistency:
        cons.para('Redundant pairs and bias jumps estimated separately per face must '
                  'agree within 3σ (METHOD.md §4.8 items 3).')
        cons.table(['pair', 'z', 'limit', 'verdict'],
                   [[k, f'{v:+.2f}', '|z| ≤ 3', _verdict(abs(v) <= 3.0)]
                    for k, v in data.consistency.items()])
    jumps = data.diagnostics.get('bias_jump')
    if isinstance(jumps, dict) and jumps:
        cons.para('Face-2 bias jumps (bias continuity between the set-ups, '
                  'METHOD.md §3.2): a flagged jump means χ is not estimable from '
                  'these data; fix χ at its attested value and re-estimate.')
        cons.table(['channel', 'jump, μg', '1σ, μg', 'z', 'verdict'],
                   [[str(ch), f"{j['value_ug']:+.3f}", f"{j['sigma_ug']:.3f}",
                     f"{j['z']:+.2f}", _verdict(not j['flagged'])]
                    for ch, j in jumps.items() if isinstance(j, dict)])
    harmonics = data.diagnostics.get('harmonics')
    if isinstance(harmonics, dict) and harmonics:
        cons.para('3φ and 4φ content of the residuals (METHOD.md §4.8 item 2): '
                  'significant amplitudes point to K₃, orientation-dependent '
                  'effects or table encoder errors.')
        cons.table(['face, channel, harmonic', 'amplitude, μg', 'p', 'verdict'],
                   [[k, f"{h['amplitude_ug']:.3f}", f"{h['p_value']:.3f}",
                     _verdict(not h['significant'])]
                    for k, h in harmonics.items() if isinstance(h, dict)])
    notes = data.diagnostics.get('notes')
    if isinstance(notes, list) and notes:
        cons.blocks.extend(('p', f'Note: {n}') for n in notes)
    sections.append(cons)

    env = Section('Predicted working-range accuracy')
    if data.envelope:
        env.para('Calibration-induced specific-force error over tilt caps, 1σ, '
                 'per axis (METHOD.md §6.3); design targets of §5.4 apply to the '
                 'horizontal channels x, y.')
        rows = []
        for cap, entry in sorted(data.envelope.items()):
            target = ENVELOPE_TARGETS_UG.get(float(cap))
            cap_ok = None if target is None else all(v <= target for v in entry['max_ug'][:2])
            rows.append([f'±{cap}°'] + [f'{v:.3f}' for v in entry['max_ug']]
                        + [f'{v:.3f}' for v in entry['rms_ug']]
                        + ['—' if target is None else f'≤ {target:.2f}', _verdict(cap_ok)])
        env.table(['cap', 'max x', 'max y', 'max z', 'RMS x', 'RMS y', 'RMS z',
                   'target (x, y)', 'verdict'], rows)
    sections.append(env)

    ctl = Section('Control test (table ±15° ⇔ block ±10°)')
    source = data.diagnostics.get('control_test', {})
    if isinstance(source, dict) and 'source' in source:
        ctl.para(f"Data: {source['source']}; limit ±{data.control_limit_ug:.2f} μg "
                 'per horizontal channel (METHOD.md §4.8 item 5).')
    if data.control_test:
        ctl.table(['face', 'φ, deg', 'x, μg', 'y, μg', 'z, μg', 'verdict (x, y)'],
                  [[str(r['face']), f"{r['phi_deg']:.1f}"]
                   + [f'{v:+.3f}' for v in r['ug']]
                   + [_verdict(all(abs(v) <= data.control_limit_ug
                                   for v in r['ug'][:2]))]
                   for r in data.control_test])
        ctl.figure('Control-test residuals',
                   figure_control(data.control_test, data.control_limit_ug))
    if data.truth_control:
        ctl.para('Against the simulated truth (virtual stand): the true block on the true stand '
                 'at the control tilts, minus the calibrated model on the stand it was told — '
                 'what a noise-free control test would show after this calibration.')
        ctl.table(['face', 'φ, deg', 'x, μg', 'y, μg', 'z, μg', 'verdict (x, y)'],
                  [[str(r['face']), f"{r['phi_deg']:.1f}"] + [f'{v:+.3f}' for v in r['ug']]
                   + [_verdict(all(abs(v) <= data.control_limit_ug for v in r['ug'][:2]))]
                   for r in data.truth_control])
        ctl.figure('Control test against the simulated truth (noise-free)',
                   figure_control(data.truth_control, data.control_limit_ug))
    sections.append(ctl)

    if z_rows:
        tru = Section('Estimate against the simulated truth')
        tru.table(['parameter', 'estimate', 'truth', '1σ', '(est − truth)/σ',
                   'verdict'],
                  [[n, _fmt(v), _fmt(t), _fmt(s), f'{z:+.2f}',
                    _verdict(abs(z) <= TRUTH_FLAG_SIGMA)] for n, v, t, s, z in z_rows])
        tru.figure('Deviation from the truth in σ units',
                   figure_truth([r[0] for r in z_rows], [r[4] for r in z_rows]))
        sections.append(tru)

    if data.missing:
        gone = Section('Not in this calibration file')
        gone.para('These sections could not be checked because the calibration file (or the '
                  'truth) does not carry what they need: ' + '; '.join(data.missing) + '.')
        sections.append(gone)
    return sections


def _flatten(value: Any, prefix: str = '') -> dict[str, Any]:
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_flatten(v, f'{prefix}{k}.' if isinstance(v, dict) else f'{prefix}{k}'))
        return out
    return {prefix.rstrip('.'): value}


def _plain(value: Any) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, float):
        return f'{value:.10g}'
    if isinstance(value, list):
        return '[' + ', '.join(_plain(v) for v in value) + ']'
    if value is None or isinstance(value, bool):
        return yaml.safe_dump(value).splitlines()[0]
    return str(value)


# ----------------------------------------------------------------------------------- rendering

_CSS = """
body{font-family:system-ui,sans-serif;max-width:1000px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:0.6em 0}td,th{border:1px solid #ccc;padding:2px 8px;
text-align:right;font-variant-numeric:tabular-nums}th{background:#f2f2f2}td:first-child{
text-align:left}.PASS{color:#11772b;font-weight:600}.FAIL{color:#b00;font-weight:700}
img{max-width:100%}figure{margin:1em 0}figcaption{color:#555;font-size:90%}
"""


def render_html(data: ReportData, title: str = 'bacal calibration report') -> str:
    """Render the report as one self-contained HTML page (figures as data URIs)."""
    out = ['<!DOCTYPE html>', '<html lang="en"><head><meta charset="utf-8">',
           f'<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>',
           f'<h1>{html.escape(title)}</h1>']
    for sec in build_sections(data):
        out.append(f'<h2>{html.escape(sec.title)}</h2>')
        for kind, block in sec.blocks:
            if kind == 'p':
                out.append(f'<p>{html.escape(block)}</p>')
            elif kind == 'table':
                header, rows = block
                out.append('<table><tr>' + ''.join(f'<th>{html.escape(h)}</th>'
                                                   for h in header) + '</tr>')
                for row in rows:
                    out.append('<tr>' + ''.join(
                        f'<td class="{c}">{c}</td>' if c in ('PASS', 'FAIL')
                        else f'<td>{html.escape(c, quote=False)}</td>'
                        for c in row) + '</tr>')
                out.append('</table>')
            else:
                caption, uri = block
                out.append(f'<figure><img alt="{html.escape(caption)}" src="{uri}">'
                           f'<figcaption>{html.escape(caption)}</figcaption></figure>')
    out.append('</body></html>')
    return '\n'.join(out) + '\n'


def render_markdown(data: ReportData, title: str = 'bacal calibration report') -> str:
    """Render the Markdown twin of the report (same tables; figures as data-URI images)."""
    out = [f'# {title}', '']
    for sec in build_sections(data):
        out += [f'## {sec.title}', '']
        for kind, block in sec.blocks:
            if kind == 'p':
                out += [block, '']
            elif kind == 'table':
                header, rows = block
                out.append('| ' + ' | '.join(header) + ' |')
                out.append('|' + '---|' * len(header))
                out += ['| ' + ' | '.join(c.replace('|', '\\|') for c in row) + ' |'
                        for row in rows]
                out.append('')
            else:
                caption, uri = block
                out += [f'![{caption}]({uri})', '']
    return '\n'.join(out)


def write_report(calibration: str | Path | Calibration, output: str | Path,
                 truth: str | Path | Mapping | None = None, markdown: bool = True) -> list[Path]:
    """Write ``output`` (HTML) and, if ``markdown``, its ``.md`` twin; return the paths written.

    Parameters
    ----------
    calibration : str, Path or Calibration
        The calibration file (path or text) or the file already read.
    output : str or Path
        Path of the HTML report; the Markdown twin goes beside it with the suffix ``.md``.
    truth : str, Path or mapping, optional
        The simulated truth (path, YAML text or parsed document).
    markdown : bool
        Also write the Markdown twin.
    """
    cal = calibration if isinstance(calibration, Calibration) else load_calibration(calibration)
    truth_doc = None
    if truth is not None:
        truth_doc = truth if isinstance(truth, Mapping) else load_yaml(truth, 'truth')
    data = from_calibration(cal, truth_doc)
    out = Path(output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(render_html(data))
    written = [out]
    if markdown:
        md = out.with_suffix('.md')
        md.write_text(render_markdown(data))
        written.append(md)
    return written
