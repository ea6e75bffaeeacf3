"""Tests of the working-envelope mapping (docs/method.md §6.3)."""

import numpy as np
import pytest

from bacal_core.model import Parameters
from bacal_core.parameters import INDEX
from bacal_core.uncertainty.covariance import CovarianceError
from bacal_core.uncertainty.envelope import working_envelope_error


def test_envelope_of_a_pure_bias_is_flat():
    cov = np.zeros((24, 24))
    cov[INDEX['b_x'], INDEX['b_x']] = 4.0
    env = working_envelope_error(cov, Parameters.zeros())
    # Central differences of ±1 μg on 1 g outputs leave ~1e-10 μg of rounding (at the ±45° cap).
    for cap in env.values():
        np.testing.assert_allclose(cap.max_ug, [2.0, 0.0, 0.0], atol=1e-9)
        np.testing.assert_allclose(cap.rms_ug, [2.0, 0.0, 0.0], atol=1e-9)


def test_envelope_rejects_shape_mismatch():
    with pytest.raises(CovarianceError, match=r"covariance 'covariance' has shape \(3, 3\)"):
        working_envelope_error(np.eye(3), Parameters.zeros())
