"""Rotation conventions of docs/method.md §1.1."""

import numpy as np
import pytest

from bacal_core.geometry import exp_so3, log_so3, polar, rot_x, rot_y, rot_z, skew


def test_elementary_rotations_follow_the_method_convention():
    a = 0.3
    c, s = np.cos(a), np.sin(a)
    np.testing.assert_array_equal(rot_x(a), [[1, 0, 0], [0, c, -s], [0, s, c]])
    np.testing.assert_array_equal(rot_y(a), [[c, 0, s], [0, 1, 0], [-s, 0, c]])
    np.testing.assert_array_equal(rot_z(a), [[c, -s, 0], [s, c, 0], [0, 0, 1]])
    stack = rot_z(np.array([0.1, 0.2]))
    assert stack.shape == (2, 3, 3)
    np.testing.assert_array_equal(stack[1], rot_z(0.2))


def test_skew_is_the_cross_product():
    v, w = np.array([1.0, -2.0, 0.5]), np.array([0.3, 0.7, -1.1])
    np.testing.assert_allclose(skew(v) @ w, np.cross(v, w), rtol=1e-15)
    with pytest.raises(ValueError, match='v must have a last dimension of 3'):
        skew([1.0, 2.0])


@pytest.mark.parametrize('angle', [0.0, 1e-9, 1e-5, 0.3, 2.0, np.pi - 1e-6])
def test_exp_log_round_trip(angle):
    axis = np.array([1.0, -2.0, 2.0]) / 3.0
    theta = axis * angle
    R = exp_so3(theta)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
    # Near π the axis comes from R + Rᵀ and loses digits as ε/(π - θ): 1e-10 at π - 1e-6.
    atol = 1e-9 if angle > 3.0 else 0.0
    np.testing.assert_allclose(log_so3(R), theta, rtol=1e-12, atol=atol)


def test_exp_about_an_axis_is_the_elementary_rotation():
    np.testing.assert_allclose(exp_so3([0.0, 0.0, 0.7]), rot_z(0.7), atol=1e-15)
    np.testing.assert_allclose(exp_so3([0.4, 0.0, 0.0]), rot_x(0.4), atol=1e-15)


def test_log_rejects_a_non_rotation():
    with pytest.raises(ValueError, match='R must be a rotation matrix: a reflection'):
        log_so3(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match='R must be finite'):
        log_so3(np.full((3, 3), np.nan))


def test_polar_decomposition_recovers_factors():
    rng = np.random.default_rng(3)
    U = exp_so3(rng.normal(size=3))
    B = rng.normal(size=(3, 3)) * 1e-3
    P0 = np.eye(3) + B + B.T
    P, Ur = polar(P0 @ U)
    np.testing.assert_allclose(P, P0, atol=1e-13)
    np.testing.assert_allclose(Ur, U, atol=1e-13)


def test_polar_rejects_reflection_and_singular():
    with pytest.raises(ValueError, match='reflection'):
        polar(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match='G is singular'):
        polar(np.diag([1.0, 1.0, 0.0]))
