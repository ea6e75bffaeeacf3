"""Tests of the calibration file writer and its strict reader (bacal-calibration/1)."""

import math

import numpy as np
import pytest
import yaml

from bacal_core.files.calfile import (CalibrationFileError, checksum_of, format_calibration,
                                      NotAcceptedError, read_calibration)
from bacal_core.geometry import exp_so3
from bacal_core.parameters import PARAMETER_NAMES, REPORT_UNITS
from bacal_core.units import ARCSEC

TRUTH = dict(zip(PARAMETER_NAMES, [250, -180, 120, 150, -90, 210, 40, -25, 30, 12, -8, 15, 10,
                                   -6, 7, -9, 5, -4, 120, -90, 200, 15, -10, 8]))
C = exp_so3(np.array([120.0, -90.0, 200.0]) * ARCSEC) @ exp_so3(np.array([0.0, 0.0, 0.3]))


def sample_text(**sections) -> str:
    rng = np.random.default_rng(3)
    params = {n: (TRUTH[n] + 0.1 * rng.standard_normal(), 0.5 + rng.random())
              for n in PARAMETER_NAMES}
    return format_calibration(params, C, sections or {'stand': {'gamma_deg': 45.0}})


def resign(text: str) -> str:
    """Replace the checksum line after an edit, so only the edit itself is under test."""
    body = text[:text.rindex('checksum: ')]
    return body + f'checksum: {checksum_of(body)}\n'


def edit(text: str, old: str, new: str) -> str:
    assert old in text, old
    return resign(text.replace(old, new, 1))


def test_round_trip_is_exact():
    text = sample_text(stand={'gamma_deg': 45.0, 'level_arcsec': [0.2, -0.1]},
                       provenance={'software': 'bacal'})
    cal = read_calibration(text)
    doc = yaml.safe_load(text)
    assert cal.names == list(PARAMETER_NAMES)
    for name in PARAMETER_NAMES:
        assert cal.values[name] == doc['parameters'][name]['value']
        assert cal.units[name] == REPORT_UNITS[name]
    np.testing.assert_array_equal(cal.C_stand_block, C)
    assert cal.sections['stand']['level_arcsec'] == [0.2, -0.1]
    assert cal.checksum == checksum_of(text[:text.rindex('checksum: ')])


def test_contract_shape():
    doc = yaml.safe_load(sample_text())
    assert list(doc)[:3] == ['format', 'parameters', 'alignment']
    assert doc['format'] == 'bacal-calibration/1'
    assert doc['parameters']['m_x'].keys() == {'value', 'sigma', 'unit'}
    assert doc['parameters']['k_xy']['unit'] == 'ug/g2'
    assert doc['alignment'].keys() == {'C_stand_block'}
    assert np.shape(doc['alignment']['C_stand_block']) == (3, 3)
    assert doc['checksum'].startswith('sha256:')


def test_reads_a_path(tmp_path):
    path = tmp_path / 'calibration.yaml'
    path.write_text(sample_text())
    assert read_calibration(path).values == read_calibration(str(path)).values


def test_to_parameters_reproduces_the_alignment():
    params = read_calibration(sample_text()).to_parameters()
    np.testing.assert_allclose(params.C_stand_block, C, atol=1e-15)
    assert params.report()['b_x'] == pytest.approx(TRUTH['b_x'], abs=1.0)


def test_writer_refuses_non_finite_values():
    params = {n: (1.0, 1.0) for n in PARAMETER_NAMES}
    params['k_z'] = (math.nan, 1.0)
    with pytest.raises(CalibrationFileError, match=r'k_z.*non-finite'):
        format_calibration(params, np.eye(3))


def test_writer_refuses_unknown_section():
    with pytest.raises(CalibrationFileError, match='bogus: unknown section'):
        format_calibration({n: (1.0, 1.0) for n in PARAMETER_NAMES}, np.eye(3), {'bogus': {}})


def test_rejects_wrong_format():
    text = edit(sample_text(), 'format: bacal-calibration/1', 'format: bacal-calibration/2')
    with pytest.raises(CalibrationFileError, match=r"format: 'bacal-calibration/2' is not"):
        read_calibration(text)


def test_rejects_missing_format():
    text = edit(sample_text(), 'format: bacal-calibration/1\n', '')
    with pytest.raises(CalibrationFileError, match='format: missing'):
        read_calibration(text)


def test_rejects_missing_parameter():
    doc = sample_text()
    line = next(ln for ln in doc.splitlines(keepends=True) if ln.startswith('  eta_xz:'))
    with pytest.raises(CalibrationFileError, match=r'missing parameter\(s\) eta_xz'):
        read_calibration(edit(doc, line, ''))


def test_rejects_unknown_parameter():
    doc = sample_text()
    line = next(ln for ln in doc.splitlines(keepends=True) if ln.startswith('  chi:'))
    text = edit(doc, line, line + line.replace('  chi:', '  psi:'))
    with pytest.raises(CalibrationFileError, match='parameters.psi: unknown parameter'):
        read_calibration(text)


def test_rejects_wrong_unit():
    doc = sample_text()
    line = next(ln for ln in doc.splitlines(keepends=True) if ln.startswith('  m_y:'))
    text = edit(doc, line, line.replace('unit: ppm', 'unit: ug'))
    with pytest.raises(CalibrationFileError, match=r"parameters.m_y.unit: wrong unit 'ug'"):
        read_calibration(text)


def test_rejects_non_finite_value():
    doc = sample_text()
    line = next(ln for ln in doc.splitlines(keepends=True) if ln.startswith('  b_z:'))
    value = line.split('value: ')[1].split(',')[0]
    text = edit(doc, line, line.replace(f'value: {value}', 'value: .nan'))
    with pytest.raises(CalibrationFileError, match=r'parameters.b_z.value: non-finite'):
        read_calibration(text)


def test_rejects_negative_sigma():
    doc = sample_text()
    line = next(ln for ln in doc.splitlines(keepends=True) if ln.startswith('  k_x:'))
    sigma = line.split('sigma: ')[1].split(',')[0]
    text = edit(doc, line, line.replace(f'sigma: {sigma}', f'sigma: -{sigma}'))
    with pytest.raises(CalibrationFileError, match=r'parameters.k_x.sigma: negative sigma'):
        read_calibration(text)


def test_rejects_non_orthonormal_alignment():
    params = {n: (1.0, 1.0) for n in PARAMETER_NAMES}
    skewed = np.eye(3)
    skewed[0, 1] = 1e-6
    text = format_calibration(params, skewed)
    with pytest.raises(CalibrationFileError,
                       match=r'C_stand_block must be a rotation matrix: not orthonormal, '
                       r'.* = 1e-06'):
        read_calibration(text)


def test_rejects_reflection():
    params = {n: (1.0, 1.0) for n in PARAMETER_NAMES}
    text = format_calibration(params, np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(CalibrationFileError,
                       match='C_stand_block must be a rotation matrix: a reflection'):
        read_calibration(text)


def test_rejects_checksum_mismatch():
    doc = sample_text()
    line = next(ln for ln in doc.splitlines(keepends=True) if ln.startswith('  b_x:'))
    tampered = doc.replace(line, line.replace('value: ', 'value: 1'), 1)
    with pytest.raises(CalibrationFileError, match='checksum: mismatch'):
        read_calibration(tampered)


def test_rejects_missing_checksum():
    doc = sample_text()
    with pytest.raises(CalibrationFileError, match='checksum: missing'):
        read_calibration(doc[:doc.rindex('checksum: ')])


def test_rejects_unknown_top_level_section():
    text = edit(sample_text(), 'stand:', 'standd:')
    with pytest.raises(CalibrationFileError, match='standd: unknown section'):
        read_calibration(text)


def test_writer_refuses_values_yaml_cannot_carry():
    with pytest.raises(CalibrationFileError, match=r'provenance.when: cannot write a value'):
        format_calibration({n: (1.0, 1.0) for n in PARAMETER_NAMES}, np.eye(3),
                           {'provenance': {'when': object()}})


def test_an_old_file_without_acceptance_is_not_accepted_and_not_compensated():
    cal = read_calibration(sample_text())
    assert cal.status == 'not_accepted' and cal.reasons == ['no acceptance status']
    with pytest.raises(NotAcceptedError, match=r'not accepted \(no acceptance status\); '
                       'recalibrate, or pass accept_unaccepted=True'):
        cal.compensator()
    assert cal.compensator(accept_unaccepted=True).T.shape == (3, 3)


def test_acceptance_round_trip():
    text = sample_text(acceptance={'status': 'not_accepted', 'reasons': ['χ²: too large']})
    cal = read_calibration(text)
    assert not cal.accepted and cal.reasons == ['χ²: too large']
    text = sample_text(acceptance={'status': 'accepted', 'reasons': []})
    assert read_calibration(text).accepted


@pytest.mark.parametrize('section, match', [
    ({'status': 'maybe', 'reasons': []}, "acceptance.status: 'maybe' is neither"),
    ({'status': 'accepted'}, r'acceptance: expected \{status, reasons\}'),
    ({'status': 'accepted', 'reasons': ['x']}, "1 reason\\(s\\) with status 'accepted'"),
    ({'status': 'not_accepted', 'reasons': []}, "0 reason\\(s\\) with status 'not_accepted'"),
    ({'status': 'not_accepted', 'reasons': [3]}, 'acceptance.reasons: expected a list of'),
])
def test_a_malformed_acceptance_section_is_refused(section, match):
    with pytest.raises(CalibrationFileError, match=match):
        read_calibration(sample_text(acceptance=section))


def alternative(**edits) -> dict:
    """Return a χ-fixed ``alternative`` section as the pipeline writes it, with ``edits``."""
    params = {n: {'value': float(TRUTH[n]), 'sigma': 0.5, 'unit': REPORT_UNITS[n]}
              for n in PARAMETER_NAMES}
    params.update({f'jump2_b_{ch}': {'value': 6.0, 'sigma': 0.7, 'unit': 'ug'} for ch in 'xyz'})
    section = {'reason': 'face-2 bias jump flagged with χ estimated (jump_b_x)',
               'options': {'chi_mode': 'fixed', 'chi_arcsec': 8.0, 'chi_sigma_arcsec': 0.5},
               'parameters': params, 'chi2': 44.7, 'dof': 58,
               'verdict': {'status': 'accepted', 'reasons': []}}
    section.update(edits)
    return section


def test_alternative_round_trip():
    cal = read_calibration(sample_text(acceptance={'status': 'not_accepted',
                                                   'reasons': ['jump_b_x: jumped']},
                                       alternative=alternative()))
    alt = cal.sections['alternative']
    assert alt['options']['chi_mode'] == 'fixed' and alt['parameters']['jump2_b_z']['value'] == 6
    # the file's own calibration is untouched by it
    assert 'jump2_b_x' not in cal.values and not cal.accepted


@pytest.mark.parametrize('edits, match', [
    ({'reason': ''}, 'alternative.reason: expected a non-empty string'),
    ({'options': {'chi_mode': 'estimate', 'chi_arcsec': 8.0, 'chi_sigma_arcsec': 0.5}},
     r'alternative.options: expected \{chi_mode: fixed'),
    ({'options': {'chi_mode': 'fixed', 'chi_arcsec': None, 'chi_sigma_arcsec': 0.5}},
     'alternative.options.chi_arcsec: expected a number'),
    ({'options': {'chi_mode': 'fixed', 'chi_arcsec': 8.0, 'chi_sigma_arcsec': -1.0}},
     'alternative.options.chi_sigma_arcsec: negative sigma'),
    ({'parameters': {n: {'value': 1.0, 'sigma': 1.0, 'unit': REPORT_UNITS[n]}
                     for n in PARAMETER_NAMES}},
     'alternative.parameters: a χ-fixed estimate without jump2_b_x, jump2_b_y, jump2_b_z'),
    ({'parameters': {'b_x': {'value': 1.0, 'sigma': 1.0, 'unit': 'ug'}}},
     'alternative.parameters: missing parameter'),
    ({'chi2': 'large'}, "alternative.chi2: expected a number, got 'large'"),
    ({'verdict': {'status': 'accepted', 'reasons': ['x']}},
     r'alternative.verdict.reasons: 1 reason\(s\) with status'),
    ({'extra': 1}, r'alternative: expected \{chi2, dof, options, parameters, reason, verdict\}'),
])
def test_a_malformed_alternative_section_is_refused(edits, match):
    with pytest.raises(CalibrationFileError, match=match):
        read_calibration(sample_text(alternative=alternative(**edits)))


def test_a_wrong_unit_in_the_alternative_names_its_key():
    section = alternative()
    section['parameters']['jump2_b_y']['unit'] = 'ppm'
    with pytest.raises(CalibrationFileError, match='alternative.parameters.jump2_b_y.unit: wrong'):
        read_calibration(sample_text(alternative=section))
