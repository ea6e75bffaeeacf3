"""The report's layout: `ReportData` to sections of paragraphs, tables and figures, one each.

`build_sections` lists them in order; `bacal_core.report.render` turns the same sections into
HTML and Markdown, so the two formats cannot drift apart. Every PASS/FAIL shown is the file's
own (`bacal_core.report.content`); ``—`` where the file states no verdict.
"""

from dataclasses import dataclass, field
from datetime import datetime, timezone
import math
from typing import Any, Callable

import numpy as np
import yaml

from bacal_core.geometry import log_so3
from bacal_core.parameters import PARAMETERS
from bacal_core.report.content import (CHANNELS, MOUNTING, ParameterRow, ReportData,
                                       TRUTH_FLAG_SIGMA, truth_rows)
from bacal_core.report.figures import (figure_control, figure_convergence, figure_residuals,
                                       figure_truth)


@dataclass
class Section:
    r"""
    One report section: an anchor (its HTML id), a title and its blocks in order.

    Blocks are paragraphs, tables and figures.

    Text may hold inline math between ``$`` signs in a small TeX subset (``_``, ``^``, braces,
    ``\,``): the HTML shows it with sub- and superscripts, the Markdown keeps it as TeX.
    """

    anchor: str
    title: str
    blocks: list[tuple[str, Any]] = field(default_factory=list)
    tone: str = ''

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


#: Reporting units as a reader writes them.
UNIT_TEXT = {'ug': 'μg', 'ug/g2': 'μg/g²', 'arcsec': '″', 'ppm': 'ppm'}

#: What each parameter is, by its family (`bacal_core.parameters.FAMILIES`).
MEANING = {'b': 'bias', 'm': 'scale-factor error', 'eta': 'non-orthogonality (full angle)',
           'k': 'quadratic nonlinearity', 'k_cross': 'cross-coupling',
           'e': 'mounting about the block axis', 'beta': 'face-2 error in a vertical plane',
           'chi': 'elevation of the table axis'}
_FAMILY_OF = {p.name: p.family for p in PARAMETERS}


def _fmt(value: float, digits: int = 3) -> str:
    if value == 0.0:
        return '0'
    if abs(value) >= 1e5 or abs(value) < 1e-3:
        return f'{value:.{digits}e}'
    return f'{value:.{digits}f}'


def _verdict(ok: bool | None) -> str:
    return '—' if ok is None else ('PASS' if ok else 'FAIL')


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
        return f'{value:.7g}'
    if isinstance(value, list):
        return '[' + ', '.join(_plain(v) for v in value) + ']'
    if value is None or isinstance(value, bool):
        return yaml.safe_dump(value).splitlines()[0]
    return str(value)


def _within(ug: list[float], limit_ug: float) -> bool:
    return all(abs(v) <= limit_ug for v in ug[:2])


def summary_line(data: ReportData) -> str:
    """Return the one-line verdict of the report (also printed by the demo and the run)."""
    if data.overall is None:
        text = 'verdict —: the calibration file states no verdict (accuracy.passed)'
    elif data.failed:
        text = f'verdict {_verdict(data.overall)}: failed {", ".join(data.failed)}'
    elif not data.overall:
        text = 'verdict FAIL: the calibration file says accuracy.passed = false'
    else:
        text = 'verdict PASS: every check passed'
    z_rows = truth_rows(data)
    if z_rows:
        worst = max(z_rows, key=lambda r: abs(r[4]))
        text += f'; largest deviation from the truth {label(worst[0])} {worst[4]:+.2f}σ'
    if data.missing:
        text += f'; {len(data.missing)} section(s) not available'
    return text


def _unit(unit: str) -> str:
    return UNIT_TEXT.get(unit, unit)


def label(name: str) -> str:
    """Return how the report names a parameter: δe_x for the mounting, the file's name else."""
    return f'δ{name}' if name in MOUNTING else name


def verdict_section(data: ReportData) -> Section:
    """Return the headline: the file's verdict with its failed checks, then the key figures."""
    if data.overall is None:
        sec = Section('verdict', 'No verdict in this calibration file', tone='none')
        sec.para('The file has no accuracy.passed: the pipeline did not judge this calibration.')
    elif data.overall:
        sec = Section('verdict', 'Calibration accepted', tone='accepted')
        sec.para(f'Every one of the {len(data.checks)} acceptance checks of the calibration file '
                 'passed (docs/method.md §4.8, §5.4).' if data.checks
                 else 'The calibration file says accuracy.passed = true.')
    else:
        sec = Section('verdict', 'Calibration not accepted', tone='rejected')
        sec.para(f'Failed checks: {", ".join(data.failed)}.' if data.failed
                 else 'The calibration file says accuracy.passed = false.')
    fails = [r.name for r in data.parameters if r.passed is False]
    sec.para(f'{len(data.parameters)} parameters; '
             + (f'{len(fails)} do not meet the docs/method.md §5.4 requirement: '
                f'{", ".join(fails)}.' if fails
                else 'every parameter with a requirement meets it (1σ).'))
    if data.chi2 is not None and data.dof is not None and data.chi2_verdict:
        v = data.chi2_verdict
        sec.para(f'χ² = {data.chi2:.2f} for {data.dof:g} degrees of freedom '
                 f'(99% limit {v["limit"]:.1f}, p = {v["p"]:.3f}): {_verdict(v["ok"])}.')
    z_rows = truth_rows(data)
    if z_rows:
        worst = max(z_rows, key=lambda r: abs(r[4]))
        sec.para(f'Against the simulated truth the largest deviation is '
                 f'{label(worst[0])} at {worst[4]:+.2f}σ.')
    if data.missing:
        sec.para(f'{len(data.missing)} part(s) of the report cannot be shown: the file does not '
                 'carry what they need (listed after the figures).')
    origin = _origin(data.info)
    if origin:
        sec.para(origin)
    return sec


def _origin(info: dict[str, Any]) -> str:
    prov, run = info.get('provenance') or {}, info.get('run') or {}
    parts = [f'{k} {prov[k]}' for k in ('source', 'plan') if k in prov]
    if 'n_dwells' in run:
        parts.append(f'{run["n_dwells"]} dwells')
    if 't_start_s' in run and 't_end_s' in run:
        parts.append(f'{_clock(run["t_start_s"])} to {_clock(run["t_end_s"])}')
    if 'version' in prov:
        parts.append(f'{prov.get("software", "software")} {prov["version"]}')
    return ('Run: ' + ', '.join(parts) + '. Provenance and run tables are at the end.'
            if parts else '')


def _clock(stamp: Any) -> str:
    if isinstance(stamp, (int, float)) and not isinstance(stamp, bool) and stamp > 1e8:
        return datetime.fromtimestamp(stamp, timezone.utc).strftime('%Y-%m-%d %H:%M:%S UTC')
    if isinstance(stamp, (int, float)) and not isinstance(stamp, bool):
        return f'{stamp:.7g} s'
    return _plain(stamp)


def parameters_section(data: ReportData) -> Section:
    """Return every parameter with its 1σ, requirement and the file's verdict."""
    sec = Section('parameters', 'Calibrated parameters')
    sec.para('σ is the 1σ uncertainty of the calibration file (noise plus the consider terms of '
             'docs/method.md §6.2 where their priors are given); pass means σ ≤ the requirement '
             'of docs/method.md §5.4.')
    if data.mounting is not None:
        sec.para("The mounting rows δe_x, δe_y, δe_z are the small rotation about the block's "
                 'axes after the estimated alignment: $C_{O←O_k} = Ĉ_k\\,\\mathrm{Exp}(δe)$, '
                 'zero at the estimate (the nominal R_n re-based on it, docs/method.md §4.6), '
                 'with its σ. The whole rotation is under "Mounting".')
    sec.table(['parameter', 'value', '1σ', 'unit', 'requirement (1σ)', 'verdict', 'what it is'],
              [[label(r.name), '0' if r.name in MOUNTING else _fmt(r.value), _fmt(r.sigma),
                _unit(r.unit), '—' if r.requirement is None else f'≤ {r.requirement:g}',
                _verdict(r.passed), MEANING.get(_FAMILY_OF.get(r.name, ''), '')]
               for r in data.parameters])
    return sec


def _estimate(row: ParameterRow | None) -> str:
    return '—' if row is None else f'{_fmt(row.value)} ± {_fmt(row.sigma)}'


def bias_jump_section(data: ReportData) -> Section | None:
    """Return the χ-estimated and χ-fixed estimates side by side (None without a flagged jump)."""
    alt = data.alternative
    if alt is None and not any(label.startswith('jump_b_') for label in data.failed):
        return None
    sec = Section('jump', 'Bias jump between the faces')
    sec.para("The block's biases changed between the two face set-ups (a power cycle or a "
             'shock, for instance): with biases taken as continuous the two faces disagree, '
             'so χ, which is estimated from that continuity, cannot be trusted and this '
             'calibration is not accepted (docs/method.md §3.1, §3.2). Holding χ at its '
             'attested value instead estimates a bias jump per channel for face 2.')
    chi = 'X' if alt is None else f'{alt.chi_arcsec:g}'
    if alt is None:
        sec.para('The stand attests no χ (chi_arcsec with chi_sigma_arcsec), so no χ-fixed '
                 'estimate was made.')
    else:
        sec.para(f'{alt.reason[:1].upper()}{alt.reason[1:]}. Both estimates of the same '
                 'dwells, value ± 1σ; the file keeps the χ-estimated one as its calibration.')
        main = {r.name: r for r in data.parameters}
        other = {r.name: r for r in alt.parameters}
        names = list(main) + [n for n in other if n not in main]
        fixed = f'χ fixed at {alt.chi_arcsec:.3g} ± {alt.chi_sigma_arcsec:.3g}″'
        rows = [[n, _estimate(main.get(n)), _estimate(other.get(n)),
                 _unit((main.get(n) or other[n]).unit)] for n in names]
        rows.append(['χ² / dof', '—' if data.chi2 is None or data.dof is None
                     else f'{data.chi2:.2f} / {data.dof:g}', f'{alt.chi2:.2f} / {alt.dof:g}', ''])
        rows.append(['verdict', {None: '—', True: 'accepted', False: 'not accepted'}[data.overall],
                     alt.status.replace('_', ' '), ''])
        sec.table(['parameter', 'χ estimated (this calibration)', fixed, 'unit'], rows)
        if alt.reasons:
            sec.para('The χ-fixed estimate fails: ' + '; '.join(alt.reasons) + '.')
    sec.para('To make the χ-fixed estimate the calibration, re-estimate the recording with χ '
             f'fixed: ./bacal replay RECORDING --chi fixed --chi-arcsec {chi}')
    return sec


def _vec(values: Any, unit: str, digits: int) -> str:
    return '(' + ', '.join(f'{v:+.{digits}f}{unit}' for v in values) + ')'


def mounting_section(data: ReportData) -> Section:
    """Return the alignment matrix and the same rotation as angles, apart from its σ."""
    sec = Section('mounting', 'Mounting: the alignment $C_k = C_{O←O_k}$')
    sec.para('$v^{O} = C_k\\,v^{O_k}$: block coordinates to the stand frame O '
             '(docs/method.md §3.3), alignment.C_stand_block in the calibration file. The INS '
             'applies $f^{G} = C_{G←O}\\,C_k\\,A^{-1}\\,u$ (docs/method.md §8.2).')
    sec.table(['stand ← block', 'block x', 'block y', 'block z'],
              [[f'stand {a}'] + [f'{v:+.9f}' for v in data.C_stand_block[i]]
               for i, a in enumerate(CHANNELS)])
    m = data.mounting
    if m is None:
        cos = max(-1.0, min(1.0, (np.trace(data.C_stand_block) - 1) / 2))
        sec.para(f'Total rotation from the identity: {math.degrees(math.acos(cos)):.6f}°.')
        return sec
    axis = m.rotvec_arcsec / np.linalg.norm(m.rotvec_arcsec) if m.angle_deg > 0 else np.zeros(3)
    nominal = ('the identity: the run was given no nominal mounting, so they are the whole '
               'rotation' if m.nominal_is_identity else
               f'R_n,0 = Exp{_vec(log_so3(m.nominal) * 180 / math.pi, "°", 4)}')
    sec.table(['quantity', 'value'], [
        ['rotation from the stand frame', f'{m.angle_deg:.4f}° about the block axis '
                                          f'{_vec(axis, "", 4)}'],
        ['rotation vector $\\mathrm{Log}\\,C_k$', _vec(m.rotvec_arcsec / 3600, '°', 5)],
        ["the file's e_x, e_y, e_z", f'{_vec(m.e_arcsec, "″", 2)} relative to the nominal '
                                     f'the run started with, {nominal} (docs/method.md §4.6)'],
        ['1σ about the block axes (δe)', _vec(m.sigma_arcsec, '″', 3).replace('+', '')]])
    return sec


def provenance_section(data: ReportData) -> Section | None:
    """Return the provenance, stand, run and estimator tables (None when the file has none)."""
    if not data.info:
        return None
    sec = Section('provenance', 'Provenance, stand and run')
    for key, value in data.info.items():
        sec.table([key, 'value'], [[k, _clock(v) if k in ('t_start_s', 't_end_s') else _plain(v)]
                                   for k, v in _flatten(value).items()])
    return sec


def residuals_section(data: ReportData) -> Section:
    """Return the RMS and peak residuals per face and channel, and the thesis's Fig. 3."""
    sec = Section('residuals', 'Residuals per dwell, channel and face')
    if not data.residuals:
        return sec
    arr = np.array([r['ug'] for r in data.residuals])
    rows = []
    for face in (1, 2):
        sel = np.array([r['face'] == face for r in data.residuals])
        if sel.any():
            rms = np.sqrt(np.mean(arr[sel] ** 2, axis=0))
            peak = np.max(np.abs(arr[sel]), axis=0)
            rows.append([str(face), str(int(sel.sum()))]
                        + [f'{v:.3f}' for v in rms] + [f'{v:.3f}' for v in peak])
    sec.table(['face', 'dwells', 'RMS x', 'RMS y', 'RMS z', 'max x', 'max y', 'max z'], rows)
    sec.figure('Residuals y − h(p̂) per dwell, μg',
               figure_residuals(data.residuals, data.control_limit_ug))
    return sec


def convergence_section(data: ReportData) -> Section:
    """Return the step and χ² per iteration."""
    sec = Section('convergence', 'Convergence')
    if data.iterations:
        sec.table(['iteration', 'max |δp|/σ', 'χ²'],
                  [[str(d['iteration']), _fmt(d['max_step_over_sigma']), f"{d['chi2']:.3f}"]
                   for d in data.iterations])
        sec.figure('Convergence per iteration', figure_convergence(data.iterations))
    return sec


def consistency_section(data: ReportData) -> Section:
    """Return χ², redundant pairs, bias jumps, harmonics and the diagnostics' notes."""
    sec = Section('consistency', 'χ² and consistency tests')
    if data.chi2 is not None and data.dof is not None:
        v = data.chi2_verdict
        sec.table(['test', 'value', 'limit', 'verdict'],
                  [['χ² / dof', f'{data.chi2:.2f} / {data.dof:g}',
                    f'≤ {v["limit"]:.2f} (99%)' if v else '—', _verdict(v.get('ok'))]])
    if data.consistency:
        sec.para('Redundant pairs and bias jumps estimated separately per face must agree within '
                 '3σ (docs/method.md §4.8 item 3).')
        sec.table(['pair', 'z', 'limit', 'verdict'],
                  [[k, f'{v:+.2f}', '|z| ≤ 3', _verdict(data.checks.get(k))]
                   for k, v in data.consistency.items()])
    jumps = data.diagnostics.get('bias_jump')
    if isinstance(jumps, dict) and jumps:
        sec.para('Face-2 bias jumps (bias continuity between the set-ups, docs/method.md §3.2): '
                 'a flagged jump means χ is not estimable from these data; fix χ at its '
                 'attested value and re-estimate.')
        sec.table(['channel', 'jump, μg', '1σ, μg', 'z', 'verdict'],
                  [[str(ch), f"{j['value_ug']:+.3f}", f"{j['sigma_ug']:.3f}", f"{j['z']:+.2f}",
                    _verdict(not j['flagged'])] for ch, j in jumps.items() if isinstance(j, dict)])
    harmonics = data.diagnostics.get('harmonics')
    if isinstance(harmonics, dict) and harmonics:
        sec.para('3φ and 4φ content of the residuals (docs/method.md §4.8 item 2): significant '
                 'amplitudes point to K₃, orientation-dependent effects or table encoder errors.')
        sec.table(['face, channel, harmonic', 'amplitude, μg', 'p', 'verdict'],
                  [[k, f"{h['amplitude_ug']:.3f}", f"{h['p_value']:.3f}",
                    _verdict(not h['significant'])]
                   for k, h in harmonics.items() if isinstance(h, dict)])
    notes = data.diagnostics.get('notes')
    if isinstance(notes, list) and notes:
        sec.blocks.extend(('p', f'Note: {n}') for n in notes)
    return sec


def envelope_section(data: ReportData) -> Section:
    """Return the working-range accuracy per tilt cap against the file's targets."""
    sec = Section('envelope', 'Predicted working-range accuracy')
    if not data.envelope:
        return sec
    sec.para('Calibration-induced specific-force error over tilt caps, 1σ, per axis '
             '(docs/method.md §6.3); design targets of §5.4 apply to the horizontal channels '
             'x, y.')
    rows = []
    for cap, entry in sorted(data.envelope.items()):
        target = data.envelope_targets.get(cap)
        rows.append([f'±{cap}°'] + [f'{v:.3f}' for v in entry['max_ug']]
                    + [f'{v:.3f}' for v in entry['rms_ug']]
                    + ['—' if target is None else f'≤ {target:.2f}',
                       _verdict(data.envelope_passed.get(cap))])
    sec.table(['cap', 'max x', 'max y', 'max z', 'RMS x', 'RMS y', 'RMS z', 'target (x, y)',
               'verdict'], rows)
    return sec


def _control_rows(rows: list[dict], limit_ug: float) -> list[list[str]]:
    return [[str(r['face']), f"{r['phi_deg']:.1f}"] + [f'{v:+.3f}' for v in r['ug']]
            + ['within' if _within(r['ug'], limit_ug) else 'beyond'] for r in rows]


def control_section(data: ReportData) -> Section:
    """Return the control-test tilts (the file's verdict) and those against the truth."""
    sec = Section('control', 'Control test (table ±15° ⇔ block ±10°)')
    source = data.diagnostics.get('control_test', {})
    if isinstance(source, dict) and 'source' in source:
        sec.para(f"Data: {source['source']}; limit ±{data.control_limit_ug:.2f} μg per "
                 'horizontal channel (docs/method.md §4.8 item 5).')
    header = ['face', 'φ, deg', 'x, μg', 'y, μg', 'z, μg', 'x, y vs limit']
    if data.control_test:
        sec.para(f'Control test: {_verdict(data.checks.get("control test"))}.')
        sec.figure('Control-test residuals',
                   figure_control(data.control_test, data.control_limit_ug))
        sec.table(header, _control_rows(data.control_test, data.control_limit_ug))
    if data.truth_control:
        sec.para('Against the simulated truth (virtual stand): the true block on the true stand '
                 'at the control tilts, minus the calibrated model on the stand it was told — '
                 'what a noise-free control test would show after this calibration.')
        sec.figure('Control test against the simulated truth (noise-free)',
                   figure_control(data.truth_control, data.control_limit_ug))
        sec.table(header, _control_rows(data.truth_control, data.control_limit_ug))
    return sec


def truth_section(data: ReportData) -> Section | None:
    """Return the estimate against the simulated truth in σ units (None without a truth)."""
    z_rows = truth_rows(data)
    if not z_rows:
        return None
    sec = Section('truth', 'Estimate against the simulated truth')
    sec.table(['parameter', 'estimate', 'truth', '1σ', '(est − truth)/σ',
               f'|z| ≤ {TRUTH_FLAG_SIGMA:g}'],
              [[label(n), _fmt(v), _fmt(t), _fmt(s), f'{z:+.2f}',
                'yes' if abs(z) <= TRUTH_FLAG_SIGMA else 'no'] for n, v, t, s, z in z_rows])
    sec.figure('Deviation from the truth in σ units',
               figure_truth([label(r[0]) for r in z_rows], [r[4] for r in z_rows]))
    return sec


def missing_section(data: ReportData) -> Section | None:
    """Return what the file (or the truth) did not carry (None when nothing is missing)."""
    if not data.missing:
        return None
    sec = Section('missing', 'Not in this calibration file')
    sec.para('These sections could not be checked because the calibration file (or the truth) '
             'does not carry what they need: ' + '; '.join(data.missing) + '.')
    return sec


#: The sections in reading order: the verdict, what was calibrated, the evidence, then where it
#: came from.
SECTIONS: tuple[Callable[[ReportData], Section | None], ...] = (
    verdict_section, parameters_section, bias_jump_section, mounting_section, residuals_section,
    convergence_section, consistency_section, envelope_section, control_section, truth_section,
    missing_section, provenance_section)


def build_sections(data: ReportData) -> list[Section]:
    """Lay out the report: every section of `SECTIONS` that has something to show."""
    return [sec for make in SECTIONS if (sec := make(data)) is not None and sec.blocks]
