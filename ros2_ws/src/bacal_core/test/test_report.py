"""Tests of the calibration report (pure: no ROS) and of the ``report`` tool.

The last tests read the report as a person does: a pipeline-made calibration file, rendered and
opened in headless Chromium (no network, a throw-away profile). The screenshot must show
something, with the verdict box at the top, and the DOM must have the verdict before the
parameters before the provenance. Chromium is the Debian package ``chromium``; ``./bacal test``
installs it when it runs as root. Without it those tests skip, except under CI, where they fail.
"""

import base64
import dataclasses
import math
import os
from pathlib import Path
import re
import shutil
import subprocess

from matplotlib import image
import numpy as np
import pytest
import yaml

from bacal_core.files.calfile import format_calibration, read_calibration
from bacal_core.files.truth import parse_truth, Truth
from bacal_core.geometry import exp_so3, log_so3
from bacal_core.method.solver import EstimatorOptions
from bacal_core.parameters import ENVELOPE_TARGETS_UG, REQUIREMENTS
from bacal_core.pipeline import calibrate
from bacal_core.report import content
from bacal_core.report.content import from_calibration, load_calibration, ReportError
from bacal_core.report.render import render_html, render_markdown, write_report
from bacal_core.report.sections import build_sections, summary_line
from bacal_core.run.plan import Plan
from bacal_core.uncertainty.covariance import NoiseModel, Priors
from bacal_core.units import ARCSEC, G0
from bacal_core.validation.montecarlo import draw_truth, MonteCarloSetup, synthesize_run

NAMES = ['b_x', 'b_y', 'b_z', 'm_x', 'm_y', 'm_z', 'eta_xy', 'eta_xz', 'eta_yz', 'k_x', 'k_y',
         'k_z', 'k_xy', 'k_xz', 'k_yx', 'k_yz', 'k_zx', 'k_zy', 'e_x', 'e_y', 'e_z', 'beta_x',
         'beta_y', 'chi']
UNITS = {'b': 'ug', 'm': 'ppm', 'k': 'ug/g2'}
TRUTH = dict(zip(NAMES, [250, -180, 120, 150, -90, 210, 40, -25, 30, 12, -8, 15, 10, -6, 7, -9,
                         5, -4, 120, -90, 200, 15, -10, 8]))


def unit(name: str) -> str:
    return UNITS.get(name.split('_')[0], 'arcsec')


def synthetic_document(seed: int = 7) -> dict:
    """Build the sections of a calibration whose estimates scatter about TRUTH by their sigma."""
    rng = np.random.default_rng(seed)
    sigma = dict.fromkeys(NAMES, 0.4)
    params = {n: {'value': float(TRUTH[n] + sigma[n] * rng.standard_normal()),
                  'sigma': sigma[n], 'unit': unit(n)} for n in NAMES}
    angle = np.radians(200 / 3600)
    C = [[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0],
         [0.0, 0.0, 1.0]]
    plan = list(range(-45, 46, 15)) + list(range(135, 226, 15))
    residuals = [{'face': face, 'phi_deg': float(phi),
                  'ug': [float(v) for v in rng.normal(0.0, 0.8, 3)]}
                 for face in (1, 2) for phi in plan]
    control = [{'face': face, 'phi_deg': float(phi),
                'ug': [float(v) for v in rng.normal(0.0, 0.8, 3)]}
               for face in (1, 2) for phi in (-15, -10, -5, 0, 5, 10, 15, 165, 180, 195)]
    return {
        'format': 'bacal-calibration/1',
        'parameters': params,
        'stand': {'gamma_deg': 45.0, 'delta_arcsec': 25.0, 'level_arcsec': [0.0, 0.0],
                  'g_local_mps2': 9.8192, 'chi': {'estimated': True, 'known_arcsec': None}},
        'alignment': {'C_stand_block': [[float(v) for v in row] for row in C]},
        'diagnostics': {
            'iterations': [{'iteration': 1, 'max_step_over_sigma': 427.0, 'chi2': 9e6},
                           {'iteration': 2, 'max_step_over_sigma': 0.1, 'chi2': 61.0},
                           {'iteration': 3, 'max_step_over_sigma': 1e-8, 'chi2': 60.9}],
            'chi2': 60.9, 'dof': 60,
            'consistency': {'m_z': 0.4, 'b_z': -1.1, 'k_z': 0.2, 'jump_b_x': 0.7},
        },
        'residuals': residuals,
        'envelope': {'cap_10deg': {'max_ug': [1.8, 1.8, 1.1], 'rms_ug': [1.2, 1.2, 0.9]},
                     'cap_45deg': {'max_ug': [2.0, 2.1, 2.0], 'rms_ug': [1.5, 1.6, 1.4]}},
        'control_test': control,
        'provenance': {'source': 'test', 'seed': seed},
    }


def with_accuracy(doc: dict, failed: tuple[str, ...] = ()) -> dict:
    """Give ``doc`` the pipeline's ``accuracy`` section: σ against §5.4, the caps, ``failed``."""
    requirements = {n: {'sigma': e['sigma'], 'requirement': REQUIREMENTS[n], 'unit': e['unit'],
                        'passed': e['sigma'] <= REQUIREMENTS[n]}
                    for n, e in doc['parameters'].items()}
    checks = {f'{n} σ': r['passed'] for n, r in requirements.items()}
    checks.update(dict.fromkeys(doc['diagnostics'].get('consistency', {}), True))
    checks.update({'±10° cap': True, '±45° cap': True, 'χ²': True, 'convergence': True,
                   'control test': True})
    checks.update(dict.fromkeys(failed, False))
    doc['accuracy'] = {'requirements': requirements,
                       'envelope_targets_ug': {f'cap_{c:g}deg': t
                                               for c, t in ENVELOPE_TARGETS_UG.items()},
                       'envelope_passed': {'cap_10deg': '±10° cap' not in failed,
                                           'cap_45deg': '±45° cap' not in failed},
                       'checks': checks, 'failed': [k for k, ok in checks.items() if not ok],
                       'passed': all(checks.values())}
    return doc


def report_html(data) -> str:
    return render_html(build_sections(data))


def calibration(doc: dict):
    """Write ``doc`` with the calibration-file writer and read it back strictly."""
    params = {n: (e['value'], e['sigma']) for n, e in doc['parameters'].items()}
    sections = {k: v for k, v in doc.items() if k not in ('format', 'parameters', 'alignment')}
    return read_calibration(format_calibration(params, np.array(doc['alignment']['C_stand_block']),
                                               sections))


def full_truth():
    """Return a truth as the virtual stand writes it (parameters, R_n, stand)."""
    return parse_truth(full_truth_document())


def full_truth_document() -> dict:
    return {'parameters': {n: {'value': float(v), 'unit': unit(n)} for n, v in TRUTH.items()},
            'alignment': {'R_n': np.eye(3).tolist()},
            'stand': {'gamma_deg': 45.0, 'delta_arcsec': 25.0, 'level_arcsec': [0.0, 0.0],
                      'g_local_mps2': 9.8192}}


def figures(text: str) -> list[bytes]:
    return [base64.b64decode(m) for m in re.findall(r'data:image/png;base64,([A-Za-z0-9+/=]+)',
                                                    text)]


def test_html_is_self_contained_with_every_figure():
    data = content.from_calibration(calibration(with_accuracy(synthetic_document())), full_truth())
    text = report_html(data)
    pngs = figures(text)
    # residuals, convergence, control test, control test against the truth, truth
    assert len(pngs) == 5
    assert all(p.startswith(b'\x89PNG\r\n\x1a\n') and len(p) > 5000 for p in pngs)
    assert not re.search(r'(src|href)="(?!data:)', text), 'the page links an external resource'
    assert 'Not in this calibration file' not in text
    for title in ('Calibrated parameters', 'Mounting: the alignment', 'Residuals per dwell',
                  'Convergence', 'consistency tests', 'working-range accuracy', 'Control test',
                  'simulated truth'):
        assert title in text


def test_parameter_verdicts_are_the_files_requirements_of_method_5_4():
    doc = synthetic_document()
    doc['parameters']['m_y']['sigma'] = 5.5   # requirement 5 ppm
    doc['parameters']['k_xy']['sigma'] = 9.9  # requirement 10 ug/g2
    data = content.from_calibration(calibration(with_accuracy(doc)))
    verdicts = {r.name: r.passed for r in data.parameters}
    assert verdicts['m_y'] is False
    assert verdicts['k_xy'] is True
    assert [n for n, ok in verdicts.items() if not ok] == ['m_y']
    text = report_html(data)
    assert re.search(r'<td>m_y</td>.*<td class="FAIL">FAIL</td>', text)
    assert 'do not meet the docs/method.md §5.4 requirement: m_y.' in text


def test_every_estimated_parameter_has_a_requirement():
    assert sorted(REQUIREMENTS) == sorted(NAMES)


def test_without_the_files_verdict_the_report_shows_none():
    data = content.from_calibration(calibration(synthetic_document()))
    assert {r.passed for r in data.parameters} == {None}
    text = report_html(data)
    assert '<td>60.90 / 60</td><td>—</td><td>—</td>' in text
    assert '<td>b_z</td><td>-1.10</td><td>|z| ≤ 3</td><td>—</td>' in text
    assert 'the pipeline verdict (accuracy)' in text.split('Not in this calibration file')[1]
    assert summary_line(data).startswith('verdict —: the calibration file states no verdict')


def test_truth_deviation_is_in_sigma_units():
    doc = synthetic_document()
    doc['parameters']['b_x'] = {'value': 251.0, 'sigma': 0.5, 'unit': 'ug'}
    truth = parse_truth({'parameters': {'b_x': {'value': 250.0}, 'chi': 8.0}})
    data = content.from_calibration(calibration(doc), truth)
    rows = {r[0]: r for r in content.truth_rows(data)}
    assert sorted(rows) == ['b_x', 'chi']
    assert rows['b_x'][4] == pytest.approx(2.0)
    assert rows['chi'][4] == pytest.approx((doc['parameters']['chi']['value'] - 8.0) / 0.4)


def test_missing_sections_are_listed_not_invented():
    doc = synthetic_document()
    for key in ('residuals', 'envelope', 'control_test', 'diagnostics'):
        del doc[key]
    text = report_html(content.from_calibration(calibration(doc)))
    assert figures(text) == []
    missing = text.split('Not in this calibration file')[1]
    for what in ('diagnostics.iterations', 'diagnostics.chi2', 'diagnostics.consistency',
                 'residuals per dwell', 'envelope', 'control_test'):
        assert what in missing


def test_residual_statistics_per_face():
    doc = synthetic_document()
    data = content.from_calibration(calibration(doc))
    section = next(s for s in build_sections(data) if s.title.startswith('Residuals'))
    header, rows = section.tables[0]
    face1 = np.array([r['ug'] for r in doc['residuals'] if r['face'] == 1])
    np.testing.assert_allclose([float(v) for v in rows[0][2:5]],
                               np.sqrt(np.mean(face1 ** 2, axis=0)), atol=5e-4)
    assert rows[0][1] == '14'


def test_markdown_twin_has_the_same_tables():
    data = content.from_calibration(calibration(with_accuracy(synthetic_document())), full_truth())
    text = render_markdown(build_sections(data))
    assert text.count('![') == 5
    assert '| parameter | value | 1σ | unit | requirement (1σ) | verdict |' in text
    assert len(re.findall(r'^\| (b_x|chi) \|', text, re.MULTILINE)) == 4


def test_rejects_a_residual_on_an_unknown_face():
    doc = synthetic_document()
    doc['residuals'][3]['face'] = 3
    with pytest.raises(ReportError, match=r'residuals\[3\]\.face: expected 1 or 2, got 3'):
        content.from_calibration(calibration(doc))


def write_file(path, doc):
    params = {n: (e['value'], e['sigma']) for n, e in doc['parameters'].items()}
    sections = {k: v for k, v in doc.items() if k not in ('format', 'parameters', 'alignment')}
    path.write_text(format_calibration(params, np.array(doc['alignment']['C_stand_block']),
                                       sections))


def test_mounting_angles_are_compared_through_the_matrices():
    doc = synthetic_document()
    R_n = exp_so3(np.radians([0.5, -0.8, 2.0]))
    e_true = np.array([300.0, -200.0, 450.0]) * ARCSEC
    C_true = R_n @ exp_so3(e_true)
    error = np.array([0.8, -0.4, 1.2])  # arcsec, as a right perturbation
    C_est = C_true @ exp_so3(error * ARCSEC)
    doc['alignment']['C_stand_block'] = C_est.tolist()
    for name, e in zip(('e_x', 'e_y', 'e_z'), (7000.0, -9000.0, 3.0)):  # another nominal R_n
        doc['parameters'][name] = {'value': e, 'sigma': 0.4, 'unit': 'arcsec'}
    truth = {'parameters': {'e_x': {'value': 300.0}, 'e_y': {'value': -200.0},
                            'e_z': {'value': 450.0}},
             'alignment': {'C_stand_block': C_true.tolist()}}
    data = content.from_calibration(calibration(doc), parse_truth(truth))
    rows = {r[0]: r for r in content.truth_rows(data)}
    np.testing.assert_allclose([rows[n][4] for n in ('e_x', 'e_y', 'e_z')], error / 0.4,
                               atol=1e-6)


def test_report_tool_writes_html_and_markdown(tmp_path, capsys):
    from bacal_core.tools import report as report_cli
    cal = tmp_path / 'calibration.yaml'
    write_file(cal, synthetic_document())
    truth = tmp_path / 'truth.yaml'
    truth.write_text(yaml.safe_dump(full_truth_document()))
    out = tmp_path / 'out' / 'report.html'
    assert report_cli.main([str(cal), '--truth', str(truth), '-o', str(out)]) == 0
    assert len(figures(out.read_text())) == 5
    assert out.with_suffix('.md').is_file()
    assert f'report written: {out}' in capsys.readouterr().out


def test_report_tool_fails_with_one_clear_line(tmp_path, capsys):
    from bacal_core.tools import report as report_cli
    cal = tmp_path / 'calibration.yaml'
    write_file(cal, synthetic_document())
    cal.write_text(cal.read_text().replace('b_x: {value: ', 'b_x: {value: 1'))
    assert report_cli.main([str(cal), '-o', str(tmp_path / 'r.html')]) == 1
    err = capsys.readouterr().err
    assert err.startswith('report: calibration: checksum: mismatch') and err.count('\n') == 1
    assert report_cli.main([str(tmp_path / 'absent.yaml'), '-o', str(tmp_path / 'r.html')]) == 1
    assert 'does not exist' in capsys.readouterr().err


def test_the_files_own_verdicts_are_shown():
    doc = synthetic_document()
    doc['diagnostics'].update({
        'p_value': 0.0001, 'chi2_limit_99': 88.38, 'chi2_ok': False,
        'bias_jump': {'z': {'value_ug': 2.03, 'sigma_ug': 0.30, 'z': 6.87, 'flagged': True}},
        'harmonics': {'face1_z_3phi': {'amplitude_ug': 1.1, 'p_value': 0.02,
                                       'significant': False}},
        'notes': ['chi is not estimable: a bias jump was detected'],
        'control_test': {'limit_ug': 4.9, 'source': 'calibration dwells (in-sample)'}})
    text = report_html(content.from_calibration(calibration(with_accuracy(
        doc, failed=('b_z', 'χ²', 'jump_b_z', 'control test')))))
    # χ² 60.9 would pass on its own; the file's verdict says it failed and is what is shown
    assert re.search(r'<td>60.90 / 60</td><td>≤ 88.38 \(99%\)</td><td class="FAIL">', text)
    assert re.search(r'<td>z</td><td>\+2.030</td><td>0.300</td><td>\+6.87</td>'
                     r'<td class="FAIL">FAIL</td>', text)
    assert '<td>face1_z_3phi</td><td>1.100</td><td>0.020</td><td class="PASS">' in text
    assert 'Note: chi is not estimable: a bias jump was detected' in text
    assert 'Data: calibration dwells (in-sample); limit ±4.90 μg' in text
    # |z| = 1.1 would pass on its own; the file's check says it failed
    assert '<td>b_z</td><td>-1.10</td><td>|z| ≤ 3</td><td class="FAIL">FAIL</td>' in text
    assert 'Control test: FAIL.' in text


def test_summary_line_names_the_files_failed_checks_and_judges_nothing_again():
    doc = with_accuracy(synthetic_document(), failed=('m_y σ', 'b_z', '±45° cap', 'control test'))
    line = summary_line(content.from_calibration(calibration(doc)))
    assert line == 'verdict FAIL: failed m_y σ, b_z, ±45° cap, control test'
    doc = synthetic_document()
    doc['diagnostics']['consistency']['b_z'] = -3.5  # the pipeline let it pass: so does the report
    doc['envelope']['cap_45deg']['max_ug'][1] = 10.0
    clean = summary_line(content.from_calibration(calibration(with_accuracy(doc)),
                                                  parse_truth({'parameters': {'chi': 8.0}})))
    assert clean.startswith('verdict PASS: every check passed; largest deviation from the '
                            'truth chi ')
    doc = synthetic_document()
    doc['accuracy'] = {'passed': False}
    assert summary_line(content.from_calibration(calibration(doc))).startswith(
        'verdict FAIL: the calibration file says accuracy.passed = false')


def control_case(level_told: list[float]):
    stand = {'gamma_deg': 45.0, 'delta_arcsec': 25.0, 'level_arcsec': [0.3, -0.4],
             'g_local_mps2': 9.8192}
    R_n = exp_so3(np.radians([0.5, -0.8, 2.0]))
    e = np.array([TRUTH['e_x'], TRUTH['e_y'], TRUTH['e_z']]) * ARCSEC
    truth = {'parameters': {n: {'value': float(v)} for n, v in TRUTH.items()},
             'alignment': {'R_n': R_n.tolist()}, 'stand': stand}
    params = {n: (float(v), 0.4) for n, v in TRUTH.items()}
    told = dict(stand, level_arcsec=level_told, chi={'estimated': True, 'known_arcsec': None})
    cal = read_calibration(format_calibration(params, R_n @ exp_so3(e), {'stand': told}))
    rows = content.control_test_from_truth(cal, parse_truth(truth))
    return {(r['face'], r['phi_deg']): np.array(r['ug']) for r in rows}


def test_control_test_against_the_truth_vanishes_for_a_perfect_calibration():
    rows = control_case([0.3, -0.4])
    assert len(rows) == 28
    np.testing.assert_allclose(np.array(list(rows.values())), 0.0, atol=1e-6)


def test_control_test_against_the_truth_shows_a_level_error_on_its_face_only():
    rows = control_case([1.3, -0.4])  # λ₁ told 1″ wrong
    face1 = np.array([v for (face, _), v in rows.items() if face == 1])
    face2 = np.array([v for (face, _), v in rows.items() if face == 2])
    np.testing.assert_allclose(face2, 0.0, atol=1e-6)
    # a 1″ roll about the table axis at φ = 0 moves block X by g·1″·sin(γ + the block's ≈ 2°
    # azimuth on the face, R_n and e_z)
    azimuth = np.radians(45.0 + 2.0) + TRUTH['e_z'] * ARCSEC
    g_ug = 9.8192 / 9.80665 * ARCSEC / 1e-6
    assert abs(rows[(1, 0.0)][0]) == pytest.approx(g_ug * np.sin(azimuth), rel=2e-3)
    assert np.max(np.abs(face1[:, :2])) > 3.0


#: The repository the report's references point into (None in a workspace of the packages alone).
REPO = next((p for p in Path(__file__).resolve().parents if (p / 'docs' / 'method.md').is_file()),
            None)
FLAGS = ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
         '--disable-background-networking', '--disable-component-update', '--disable-sync']
SECTION_ID = re.compile(r'<section id="([a-z]+)"')


@pytest.fixture(scope='module')
def report(tmp_path_factory):
    """Calibrate a synthetic thesis run and write its report with the truth it was drawn from."""
    rng = np.random.default_rng(5)
    setup = MonteCarloSetup(noise=NoiseModel(sigma_ug=1.0))
    drawn = draw_truth(rng, setup)
    run = synthesize_run(drawn, Plan.build('thesis'), rng, setup)
    result = calibrate(run, EstimatorOptions(), Priors(), {'source': 'test_report_browser'})
    out = tmp_path_factory.mktemp('report')
    (out / 'calibration.yaml').write_text(result.to_yaml())
    p, s = drawn.params, drawn.stand
    truth = Truth(parameters=p.report(), C_stand_block=p.C_stand_block, R_n=p.R_n,
                  stand={'gamma_deg': math.degrees(s.gamma), 'delta_arcsec': s.delta / ARCSEC,
                         'level_arcsec': [v / ARCSEC for v in s.lambdas],
                         'g_local_mps2': s.g_ratio * G0})
    write_report(out / 'calibration.yaml', out / 'report.html', truth=truth)
    return out


def chromium() -> str:
    """Return the chromium executable; skip (fail under CI) when it is not installed."""
    path = shutil.which('chromium')
    if path is None:
        message = ('chromium is missing: the report screenshot test needs the Debian package '
                   'chromium (./bacal test installs it when run as root)')
        if os.environ.get('CI'):
            pytest.fail(message)
        pytest.skip(message)
    return path


def browse(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([chromium(), *FLAGS, f'--user-data-dir={tmp_path / "profile"}', *args],
                          capture_output=True, text=True, timeout=120, check=False)


def test_the_page_reads_verdict_then_parameters_then_provenance(report, tmp_path):
    dom = browse(tmp_path, '--dump-dom', (report / 'report.html').as_uri())
    assert dom.returncode == 0, dom.stderr[-2000:]
    ids = SECTION_ID.findall(dom.stdout)
    assert ids[0] == 'verdict' and ids[-1] == 'provenance', ids
    assert ids.index('verdict') < ids.index('parameters') < ids.index('mounting') \
        < ids.index('residuals') < ids.index('provenance')
    assert re.search(r'<section id="verdict" class="verdict accepted"><h2>Calibration accepted',
                     dom.stdout)


def test_screenshot_shows_the_report_with_the_verdict_on_top(report, tmp_path):
    png = tmp_path / 'report.png'
    shot = browse(tmp_path, f'--screenshot={png}', '--window-size=1200,2000',
                  (report / 'report.html').as_uri())
    assert shot.returncode == 0 and png.is_file(), shot.stderr[-2000:]
    assert png.stat().st_size > 50_000
    pixels = image.imread(str(png))[:, :, :3]
    assert pixels.shape[:2] == (2000, 1200)
    assert pixels.std() > 0.1, 'the screenshot is blank'
    # the green border of the "accepted" box (#11772b) is in the first 500 pixel rows
    green = np.all(np.abs(pixels - np.array([0x11, 0x77, 0x2b]) / 255) < 0.08, axis=2)
    assert green[:500].sum() > 500 and green[1000:].sum() < green[:500].sum()


def test_mounting_is_the_small_correction_with_the_whole_rotation_apart(report):
    cal = load_calibration(report / 'calibration.yaml')
    data = from_calibration(cal)
    sections = {s.anchor: s for s in build_sections(data)}
    rows = {r[0]: r for r in sections['parameters'].tables[0][1]}
    for axis in 'xyz':
        assert rows[f'δe_{axis}'][1:3] == ['0', f'{cal.sigmas[f"e_{axis}"]:.3f}']
        assert f'e_{axis}' not in rows
    quantities = dict(sections['mounting'].tables[1][1])
    whole = log_so3(cal.C_stand_block) / ARCSEC / 3600
    assert quantities['rotation vector $\\mathrm{Log}\\,C_k$'] == \
        '(' + ', '.join(f'{v:+.5f}°' for v in whole) + ')'
    assert 'the identity: the run was given no nominal mounting' in \
        quantities["the file's e_x, e_y, e_z"]


def test_mounting_names_the_nominal_the_files_e_refer_to():
    doc = synthetic_document()
    R_n = exp_so3(np.radians([0.5, -0.8, 2.0]))
    e = np.array([300.0, -200.0, 450.0])
    doc['alignment']['C_stand_block'] = (R_n @ exp_so3(e * ARCSEC)).tolist()
    for name, v in zip(('e_x', 'e_y', 'e_z'), e):
        doc['parameters'][name]['value'] = float(v)
    sections = {s.anchor: s for s in build_sections(from_calibration(calibration(doc)))}
    quantities = dict(sections['mounting'].tables[1][1])
    assert quantities["the file's e_x, e_y, e_z"].startswith(
        '(+300.00″, -200.00″, +450.00″) relative to the nominal the run started with, '
        'R_n,0 = Exp(+0.5000°, -0.8000°, +2.0000°)')


def test_math_is_rendered_and_references_resolve_in_the_repository(report):
    html = (report / 'report.html').read_text()
    text = re.sub(r'data:image/png;base64,[A-Za-z0-9+/=]+', '', html)
    markdown = (report / 'report.md').read_text()
    assert 'C<sub>O←O<sub>k</sub></sub>' in text
    assert '$C_k = C_{O←O_k}$' in markdown
    assert not re.search(r'[_^]\{|\$|\\mathrm', text), 'TeX left in the HTML'
    assert not re.search(r'(src|href)="(?!data:)', html), 'the page loads something'
    for doc in (text, markdown):
        # the specification documents outside the repository, by name
        assert not any(f'{name}.md' in doc for name in ('METHOD', 'ARCHITECTURE'))
    refs = set(re.findall(r'docs/([a-z]+\.md) §([0-9.]+[0-9])', text + markdown))
    assert ('method.md', '5.4') in refs and ('method.md', '4.6') in refs
    if REPO is None:
        pytest.skip('not run from the repository: docs/method.md is absent')
    for name, number in refs:
        doc = (REPO / 'docs' / name).read_text()
        assert re.search(rf'^#+ {re.escape(number)}[ .]', doc, re.MULTILINE), (name, number)


def test_the_verdict_is_the_headline_naming_the_failed_checks():
    doc = with_accuracy(synthetic_document(), failed=('m_y σ', 'control test'))
    sections = build_sections(content.from_calibration(calibration(doc)))
    assert [s.anchor for s in sections][:3] == ['verdict', 'parameters', 'mounting']
    assert sections[-1].anchor == 'provenance'
    html = render_html(sections)
    assert ('<section id="verdict" class="verdict rejected"><h2>Calibration not accepted</h2>\n'
            '<p>Failed checks: m_y σ, control test.</p>') in html
    markdown = render_markdown(sections)
    assert '## Calibration not accepted\n\nFailed checks: m_y σ, control test.' in markdown
    assert markdown.index('## Calibration not accepted') \
        < markdown.index('## Calibrated parameters') < markdown.index('## Provenance')
    unjudged = render_html(build_sections(content.from_calibration(calibration(
        synthetic_document()))))
    assert '<section id="verdict" class="verdict none"><h2>No verdict' in unjudged


def jump_calibration():
    """Calibrate a seeded run whose face-2 biases jumped, χ attested, and read the file back."""
    rng = np.random.default_rng(21)
    setup = MonteCarloSetup(noise=NoiseModel(sigma_ug=1.0))
    drawn = draw_truth(rng, setup)
    told = dataclasses.replace(drawn.told, chi_known=drawn.params.chi)
    run = synthesize_run(dataclasses.replace(drawn, told=told), Plan.build('thesis'), rng, setup,
                         bias_jump_ug=(6.0, 5.0, -4.0))
    result = calibrate(run, EstimatorOptions(), Priors(chi_sigma_arcsec=0.5))
    return drawn, read_calibration(result.to_yaml())


def test_a_bias_jump_shows_both_estimates_side_by_side():
    drawn, cal = jump_calibration()
    sections = build_sections(from_calibration(cal))
    assert [s.anchor for s in sections][:3] == ['verdict', 'parameters', 'jump']
    sec = sections[2]
    assert sec.title == 'Bias jump between the faces'
    text = ' '.join(b for kind, b in sec.blocks if kind == 'p')
    assert 'power cycle or a shock' in text and 'not accepted' in text
    chi = drawn.params.report()['chi']
    assert text.endswith(f'./bacal replay RECORDING --chi fixed --chi-arcsec {chi:g}')
    header, rows = sec.tables[0]
    assert header[:2] == ['parameter', 'χ estimated (this calibration)']
    assert header[2].startswith('χ fixed at ')
    rows = {r[0]: r for r in rows}
    alt = cal.sections['alternative']['parameters']
    assert rows['jump2_b_x'][1] == '—' and rows['jump2_b_x'][3] == 'μg'
    assert rows['jump2_b_x'][2].startswith(f"{alt['jump2_b_x']['value']:.3f} ± ")
    assert rows['b_x'][1].startswith(f"{cal.values['b_x']:.3f} ± ")
    assert rows['verdict'][1] == 'not accepted'
    assert '## Bias jump between the faces' in render_markdown(sections)
    assert '<section id="jump"><h2>Bias jump between the faces</h2>' in render_html(sections)


def test_no_bias_jump_section_without_a_jump():
    doc = with_accuracy(synthetic_document(), failed=('m_y σ',))
    assert 'jump' not in [s.anchor for s in build_sections(from_calibration(calibration(doc)))]


def test_a_jump_without_a_chi_fixed_estimate_says_why():
    doc = with_accuracy(synthetic_document(), failed=('jump_b_x',))
    sections = {s.anchor: s for s in build_sections(from_calibration(calibration(doc)))}
    text = ' '.join(b for kind, b in sections['jump'].blocks if kind == 'p')
    assert 'The stand attests no χ' in text
    assert text.endswith('--chi fixed --chi-arcsec X') and not sections['jump'].tables
