"""The truth.yaml schema: what the simulator writes is what the report reads."""

import numpy as np
import pytest

from bacal_core.files.truth import parse_truth, read_truth, Truth, TruthError
from bacal_core.geometry import exp_so3
from bacal_core.parameters import PARAMETER_NAMES
from bacal_core.units import ARCSEC

STAND = {'gamma_deg': 45.0, 'delta_arcsec': 25.0, 'level_arcsec': [0.3, -0.4],
         'g_local_mps2': 9.8192, 'chi_arcsec': 8.0}


def truth() -> Truth:
    R_n = exp_so3(np.radians([0.5, -0.8, 2.0]))
    return Truth(parameters={**{n: float(i) for i, n in enumerate(PARAMETER_NAMES)}, 'd_x': 0.4},
                 C_stand_block=R_n @ exp_so3(np.array([1.0, 2.0, 3.0]) * ARCSEC), R_n=R_n,
                 mounting_nominal_deg=(0.5, -0.8, 2.0), stand=STAND, known=dict(STAND),
                 sections={'scenario': 'unit', 'seed': 4})


def test_a_truth_round_trips_through_its_file(tmp_path):
    path = tmp_path / 'truth.yaml'
    path.write_text(truth().to_yaml())
    again = read_truth(path)
    assert again.parameters == truth().parameters
    np.testing.assert_array_equal(again.C_stand_block, truth().C_stand_block)
    np.testing.assert_array_equal(again.R_n, truth().R_n)
    assert (again.stand, again.known) == (STAND, STAND)
    assert again.sections == {'scenario': 'unit', 'seed': 4}
    doc = truth().to_dict()
    assert doc['format'] == 'bacal-truth/1'
    assert doc['parameters']['b_x'] == {'value': 0.0, 'unit': 'ug'}
    assert doc['parameters']['d_x'] == {'value': 0.4, 'unit': 'ug/h'}
    np.testing.assert_allclose(exp_so3(np.array(doc['alignment']['rotvec_arcsec']) * ARCSEC),
                               truth().C_stand_block, atol=1e-12)


def test_the_true_block_and_stand_come_from_the_truth():
    t = truth()
    assert t.true_parameters().report()['m_x'] == pytest.approx(3.0)
    assert t.true_stand().lambdas[0] == pytest.approx(0.3 * ARCSEC)


def test_a_partial_truth_names_what_the_control_test_lacks():
    t = parse_truth({'parameters': {'b_x': {'value': 250.0}, 'chi': 8.0}})
    assert t.parameters == {'b_x': 250.0, 'chi': 8.0}
    with pytest.raises(TruthError, match=r'truth.parameters: missing b_y'):
        t.true_parameters()
    with pytest.raises(TruthError, match=r'truth.stand: missing'):
        t.true_stand()


def test_rejects_a_truth_without_numbers():
    with pytest.raises(TruthError, match=r'truth: no numeric parameter values found'):
        parse_truth({'parameters': {'b_x': 'high'}})


def test_rejects_yaml_that_is_not_a_mapping():
    with pytest.raises(TruthError, match=r'truth text: expected a YAML mapping, got list'):
        read_truth('- 1\n- 2\n')


def test_rejects_an_alignment_that_is_not_a_rotation():
    with pytest.raises(TruthError, match=r'truth.alignment.C_stand_block must be a rotation'):
        parse_truth({'parameters': {'b_x': 1.0},
                     'alignment': {'C_stand_block': [[1, 0, 0], [0, 1, 0], [0, 0, 2]]}})
