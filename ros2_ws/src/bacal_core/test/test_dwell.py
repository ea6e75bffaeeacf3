"""Dwell and RunData validation (DESIGN.md section 3)."""

import math

import numpy as np
import pytest

from bacal_core.model import Stand
from bacal_core.run.dwell import Dwell, RunData

COV = np.eye(3) * 1e-10


def dwell(**kw):
    args = {'face': 1, 'phi': 0.1, 'y': [0.1, 0.2, 9.8], 'cov': COV, 't_start': 0.0,
            't_end': 200.0, 'phi_std': 1e-6, 'n_samples': 200}
    args.update(kw)
    return Dwell(**args)


def test_dwell_holds_read_only_arrays():
    d = dwell()
    assert d.t_mid == 100.0
    assert d.y.dtype == float
    with pytest.raises(ValueError, match='read-only'):
        d.y[0] = math.nan


@pytest.mark.parametrize('kw, message', [
    ({'face': 0}, 'Dwell.face must be a positive integer'),
    ({'face': True}, 'Dwell.face must be a positive integer'),
    ({'phi': math.nan}, 'Dwell.phi must be finite'),
    ({'y': [1.0, 2.0]}, r'Dwell.y must have shape \(3,\)'),
    ({'y': [1.0, math.inf, 2.0]}, 'Dwell.y must be finite'),
    ({'cov': np.eye(2)}, r'Dwell.cov must have shape \(3, 3\)'),
    ({'cov': np.array([[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]) * 1e-10},
     'Dwell.cov must be symmetric'),
    ({'cov': np.diag([1e-10, 0.0, 1e-10])}, 'Dwell.cov must be positive definite'),
    ({'t_start': 10.0, 't_end': 5.0}, r'Dwell.t_end \(5.0\) must not precede'),
    ({'phi_std': -1.0}, 'Dwell.phi_std must be >= 0'),
    ({'n_samples': 0}, 'Dwell.n_samples must be a positive integer'),
    ({'t_start': 'soon'}, 'Dwell.t_start must be a number'),
])
def test_dwell_rejects_bad_fields(kw, message):
    with pytest.raises(ValueError, match=message):
        dwell(**kw)


def test_run_data_faces():
    run = RunData([dwell(), dwell(face=2), dwell(phi=0.3)], Stand())
    assert run.faces == (1, 2)
    assert [d.phi for d in run.face(1)] == [0.1, 0.3]
    np.testing.assert_array_equal(run.face_indices(1), [0, 2])
    with pytest.raises(ValueError, match=r'RunData.dwells\[1\] must be a Dwell'):
        RunData([dwell(), 3], Stand())
    with pytest.raises(ValueError, match='RunData.stand must be a Stand'):
        RunData([], None)
