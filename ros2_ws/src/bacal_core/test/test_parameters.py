"""The parameter table: order, blocks, units, requirements (docs/DESIGN.md section 2)."""

import math

import numpy as np
import pytest

from bacal_core.parameters import (BLOCKS, COMPENSATION_NAMES, DRIFT_NAMES, FAMILIES,
                                   from_report, INDEX, INTRINSIC, INTRINSIC_NAMES, jump_names,
                                   N_PARAMETERS, PARAMETER_NAMES, PARAMETERS, REPORT_SCALE,
                                   report_scale_vector, REPORT_UNITS, REQUIREMENTS, to_report)
from bacal_core.units import ARCSEC, UG


def test_parameter_order_is_the_design_order():
    assert PARAMETER_NAMES == tuple(
        'b_x b_y b_z m_x m_y m_z eta_xy eta_xz eta_yz k_x k_y k_z k_xy k_xz k_yx k_yz k_zx '
        'k_zy e_x e_y e_z beta_x beta_y chi'.split())
    assert N_PARAMETERS == 24
    assert [p.index for p in PARAMETERS] == list(range(24))
    assert all(INDEX[p.name] == p.index for p in PARAMETERS)


def test_blocks_cover_the_vector_in_order():
    assert BLOCKS == {'b': slice(0, 3), 'm': slice(3, 6), 'eta': slice(6, 9),
                      'k': slice(9, 12), 'k_cross': slice(12, 18), 'e': slice(18, 21),
                      'beta': slice(21, 23), 'chi': slice(23, 24)}
    assert [n for f in FAMILIES for n in f.names] == list(PARAMETER_NAMES)


def test_compensation_subsets():
    assert INTRINSIC_NAMES == PARAMETER_NAMES[:18] and INTRINSIC == slice(0, 18)
    assert COMPENSATION_NAMES == PARAMETER_NAMES[:21]


def test_requirements_are_method_5_4():
    assert set(REQUIREMENTS) == set(PARAMETER_NAMES)
    assert (REQUIREMENTS['b_z'], REQUIREMENTS['k_xy'], REQUIREMENTS['e_z']) == (3.0, 10.0, 1.5)


def test_reporting_units():
    assert {REPORT_UNITS[n] for n in ('b_x', 'b_z')} == {'ug'}
    assert REPORT_UNITS['m_y'] == 'ppm'
    assert {REPORT_UNITS[n] for n in ('eta_xz', 'e_z', 'beta_y', 'chi')} == {'arcsec'}
    assert {REPORT_UNITS[n] for n in ('k_x', 'k_zy')} == {'ug/g2'}
    assert REPORT_UNITS['d_x'] == 'ug/h'
    assert REPORT_UNITS['jump2_b_y'] == 'ug'
    assert set(PARAMETER_NAMES) | set(DRIFT_NAMES) | set(jump_names(2)) <= set(REPORT_SCALE)


def test_round_trip():
    assert from_report('e_x', 1.0) == ARCSEC
    assert from_report('b_x', 250.0) == pytest.approx(250 * UG)
    assert from_report('d_y', 3600.0) == pytest.approx(1e-6)
    v = np.array([1.5, -2.0])
    np.testing.assert_allclose(to_report('chi', from_report('chi', v)), v, rtol=1e-15)
    np.testing.assert_allclose(report_scale_vector(['m_x', 'chi']), [1e-6, math.pi / 648000])


def test_unknown_name_is_named():
    with pytest.raises(KeyError, match="'b_w'"):
        to_report('b_w', 1.0)


def test_jump_names_need_a_second_face():
    assert jump_names(2) == ('jump2_b_x', 'jump2_b_y', 'jump2_b_z')
    with pytest.raises(ValueError, match='face must be an integer >= 2'):
        jump_names(1)
