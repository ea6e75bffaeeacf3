"""The stand drawn in 3D: the block's attitude agrees with the model's frames (method §1)."""

import math

import numpy as np
import pytest

from bacal_core.geometry import exp_so3, rot_x, rot_y, rot_z
from bacal_core.model import face_rotation, specific_force_block, Stand
from bacal_core.run import stand_view
from bacal_core.units import ARCSEC

NOMINAL = Stand()
STAND = Stand.from_report(gamma_deg=45.0, delta_arcsec=40.0, level_arcsec=(3.0, -2.0),
                          g_local_mps2=9.8192)


def shapes_by_key(*args, **kw) -> dict[str, stand_view.Shape]:
    return {s.key: s for s in stand_view.stand_shapes(*args, **kw)}


def test_the_block_z_axis_is_up_at_zero_on_face_1_as_the_specific_force():
    C = stand_view.block_attitude(0.0, 1, NOMINAL)
    np.testing.assert_allclose(C[:, 2], [0.0, 0.0, 1.0], atol=1e-15)
    f = specific_force_block(0.0, 1, NOMINAL, np.eye(3), np.zeros(3), np.zeros(2), 0.0)[0]
    np.testing.assert_allclose(f / np.linalg.norm(f), C.T @ [0.0, 0.0, 1.0], atol=1e-15)
    # X along the face-1 trace, +45 deg from the table axis in the horizontal plane
    np.testing.assert_allclose(C[:, 0], [math.sqrt(0.5), math.sqrt(0.5), 0.0], atol=1e-15)


@pytest.mark.parametrize('face', [1, 2])
@pytest.mark.parametrize('phi_deg', [-45.0, -10.0, 0.0, 30.0, 135.0, 180.0, 225.0])
def test_up_in_the_drawn_block_frame_is_the_model_specific_force(face, phi_deg):
    phi = math.radians(phi_deg)
    R_n = rot_z(0.01) @ rot_x(-0.02)
    e, beta = np.array([100.0, -50.0, 200.0]) * ARCSEC, np.array([15.0, -10.0]) * ARCSEC
    C_face1 = R_n @ exp_so3(e)
    C = stand_view.block_attitude(phi, face, STAND, C_face1, beta)
    f = specific_force_block(phi, face, STAND, R_n, e, beta, 0.0)[0]
    np.testing.assert_allclose(C.T @ [0.0, 0.0, STAND.g_ratio], f, atol=1e-14)
    expected = rot_x(phi + STAND.level(face)) @ rot_z(STAND.psi(face)) \
        @ face_rotation(face, C_face1, np.zeros(3), beta)
    np.testing.assert_allclose(C, expected, atol=1e-15)


def test_the_nominal_face_forces_of_method_1_4():
    phi = math.radians(30.0)
    for face, sign in ((1, 1.0), (2, -1.0)):
        C = stand_view.block_attitude(phi, face, NOMINAL)
        f = C.T @ [0.0, 0.0, 1.0]
        s = math.sin(phi) / math.sqrt(2.0)
        np.testing.assert_allclose(f, [sign * s, s, math.cos(phi)], atol=1e-15)


@pytest.mark.parametrize('R', [np.eye(3), rot_x(math.pi), rot_y(math.pi), rot_z(math.pi),
                               rot_x(0.3) @ rot_y(-2.0) @ rot_z(2.9), rot_y(math.pi / 2)])
def test_quaternion_of_a_rotation(R):
    x, y, z, w = stand_view.quaternion(R)
    assert w >= 0.0 and math.isclose(x * x + y * y + z * z + w * w, 1.0)
    again = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    np.testing.assert_allclose(again, R, atol=1e-12)


def test_the_drawing_turns_with_the_table_and_shows_the_mounted_face():
    still = shapes_by_key(0.0, 1, NOMINAL)
    assert list(still) == list(stand_view.SHAPE_KEYS)
    assert still['face1'].color == stand_view.MOUNTED
    assert still['face2'].color == stand_view.IDLE_FACE
    assert still['title'].text == 'φ = 0.0000°, face 1 mounted'
    turned = shapes_by_key(math.radians(90.0), 1, NOMINAL)
    # the platter's index mark goes from the top to +y... and the base stays
    np.testing.assert_allclose(still['index'].position, [0.0, 0.0, 0.24], atol=1e-12)
    np.testing.assert_allclose(turned['index'].position, [0.0, -0.24, 0.0], atol=1e-12)
    np.testing.assert_array_equal(turned['base'].position, still['base'].position)
    # the block sits outside its face: its centre is on the face's outer normal side
    for face in (1, 2):
        shapes = shapes_by_key(0.0, face, NOMINAL)
        normal = rot_z(NOMINAL.psi(face))[:, 1]
        offset = shapes['block'].position - shapes[f'face{face}'].position
        assert offset @ normal == pytest.approx(stand_view.PLATE / 2 + stand_view.BLOCK_EDGE / 2)
        for k, key in enumerate(('block_x', 'block_y', 'block_z')):
            arrow = shapes[key]
            direction = arrow.points[1] - arrow.points[0]
            np.testing.assert_allclose(direction / np.linalg.norm(direction),
                                       shapes['block'].rotation[:, k], atol=1e-15)
        # the bracket prism's corners are all on the inner side of the mounted face
        middle = shapes[f'face{face}'].position
        inner = (shapes['bracket'].points - middle) @ normal
        assert np.all(inner <= stand_view.PLATE / 2 + 1e-12)


def test_without_a_face_or_a_reading_the_block_is_not_drawn():
    shapes = shapes_by_key(None, 0, NOMINAL)
    assert not set(stand_view.BLOCK_KEYS) & set(shapes)
    assert shapes['title'].text == 'no table reading yet, no face mounted'
    assert shapes['face1'].color == shapes['face2'].color == stand_view.IDLE_FACE


def test_a_shape_names_a_bad_key_or_kind():
    with pytest.raises(ValueError, match='key must be one of'):
        stand_view.Shape('table', 'cube', np.zeros(3), np.eye(3), np.ones(3), stand_view.GREY)
    with pytest.raises(ValueError, match='kind must be one of'):
        stand_view.Shape('base', 'sphere', np.zeros(3), np.eye(3), np.ones(3), stand_view.GREY)
