"""Tests of the INS-side compensation (docs/method.md §8.1-§8.2)."""

import numpy as np
import pytest

from bacal_core.compensation import Compensator, factory_alignment, interchangeability_error_arcsec
from bacal_core.files.calfile import format_calibration, read_calibration
from bacal_core.geometry import exp_so3
from bacal_core.model import block_output, Parameters
from bacal_core.parameters import PARAMETER_NAMES
from bacal_core.units import ARCSEC, G0


def raw_block(seed: int = 5) -> Parameters:
    """Draw parameters of a realistic raw block (docs/method.md §7.2), degrees of misalignment."""
    rng = np.random.default_rng(seed)
    report = dict.fromkeys(PARAMETER_NAMES, 0.0)
    for n in PARAMETER_NAMES:
        family = n.split('_')[0]
        sigma = {'b': 1000.0, 'm': 1000.0, 'eta': 300.0, 'k': 30.0, 'e': 100.0}.get(family, 0.0)
        report[n] = sigma * rng.standard_normal()
    return Parameters.from_report(report, R_n=exp_so3(np.array([0.02, -0.03, 0.5])))


def unit_forces(n: int, seed: int = 1) -> np.ndarray:
    v = np.random.default_rng(seed).standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_inverts_the_forward_model_to_1e_12_g():
    params = raw_block()
    f_stand = unit_forces(200)
    y = block_output(f_stand @ params.C_stand_block, params) * G0
    comp = Compensator(params, params.C_stand_block)
    err = np.max(np.abs(comp.stand_frame(y) - f_stand * G0)) / G0
    assert err < 1e-12


def test_fixed_point_passes_matter():
    params = raw_block()
    f_stand = unit_forces(200)
    y = block_output(f_stand @ params.C_stand_block, params) * G0
    errors = [np.max(np.abs(Compensator(params, params.C_stand_block, passes=p).stand_frame(y)
                            - f_stand * G0)) / G0 for p in (1, 3)]
    assert errors[0] > 1e-10 > 1e-12 > errors[1]


def test_single_sample_shape_and_g_frame():
    params = raw_block()
    C_G_O = exp_so3(np.array([0.1, 0.2, -0.3]))
    comp = Compensator(params, params.C_stand_block, C_G_O)
    y = block_output(np.array([[0.1, -0.2, 0.97]]), params)[0] * G0
    f_o = comp.stand_frame(y)
    assert f_o.shape == (3,)
    np.testing.assert_allclose(comp.g_frame(y), C_G_O @ f_o, rtol=0, atol=1e-14)


def test_linear_part_is_T():
    params = raw_block()
    params.vector[9:18] = 0.0
    comp = Compensator(params, params.C_stand_block, exp_so3(np.array([0.0, 0.1, 0.0])))
    y = block_output(unit_forces(5), params)
    u = (y - params.b) / (1.0 + params.m)
    np.testing.assert_allclose(comp.g_frame(y * G0) / G0, u @ comp.T.T, rtol=0, atol=1e-15)


def test_calibration_file_compensator_matches_parameters():
    params = raw_block()
    report = params.report()
    text = format_calibration({n: (v, 1.0) for n, v in report.items()}, params.C_stand_block,
                              {'acceptance': {'status': 'accepted', 'reasons': []}})
    comp = read_calibration(text).compensator()
    f_stand = unit_forces(20)
    y = block_output(f_stand @ params.C_stand_block, params) * G0
    np.testing.assert_allclose(comp.stand_frame(y), f_stand * G0, rtol=0, atol=1e-11)


def test_factory_alignment_and_interchangeability():
    C_G_O = exp_so3(np.array([0.01, -0.02, 1.2]))
    C_k0, C_k1 = exp_so3(np.array([0.0, 0.0, 0.4])), exp_so3(np.array([0.3, 0.0, 0.0]))
    measured_k0 = C_G_O @ C_k0
    np.testing.assert_allclose(factory_alignment(measured_k0, C_k0), C_G_O, atol=1e-15)
    measured_k1 = C_G_O @ C_k1 @ exp_so3(np.array([1.5, 0.0, 0.0]) * ARCSEC)
    assert interchangeability_error_arcsec(measured_k1, C_G_O, C_k1) == pytest.approx(1.5,
                                                                                      rel=1e-6)


def test_rejects_non_rotation_alignment():
    with pytest.raises(ValueError, match='C_stand_block must be a rotation matrix'):
        Compensator(raw_block(), np.diag([1.0, 1.0, 1.001]))


def test_rejects_bad_output_shape():
    comp = Compensator(raw_block(), np.eye(3))
    with pytest.raises(ValueError, match=r'y_mps2: expected shape \(3,\) or \(N, 3\)'):
        comp.stand_frame(np.zeros((4, 2)))


def test_rejects_non_finite_output():
    comp = Compensator(raw_block(), np.eye(3))
    with pytest.raises(ValueError, match='y_mps2: non-finite'):
        comp.stand_frame(np.array([0.0, np.inf, 9.8]))


def test_rejects_zero_passes():
    with pytest.raises(ValueError, match='passes: expected an integer >= 1'):
        Compensator(raw_block(), np.eye(3), passes=0)
