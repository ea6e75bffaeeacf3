"""The stand drawn in 3D: table, bracket faces and block in their attitude at a table reading.

The drawing frame ``stand`` (`FRAME`) is the table base B of docs/method.md §1.3: x along the
rotation axis, z up (the axis elevation χ, arcseconds, is not drawn). The platter P turns by
φ + λⱼ about x, ``C_{B←P} = R_x(φ + λⱼ)``. On it the bracket is a vertical prism whose two
mounting faces have their traces at ψ₁ = +γ and ψ₂ = −(γ + Δ) from the axis
(``C_{P←Fⱼ} = R_z(ψⱼ)``, x along the trace, y along the face's outer normal, z up: the normal
of face 3, its top), and the block sits on the mounted face, ``C_{Fⱼ←O}`` (nominal: the
identity, the block seated X along the trace, Y along the normal, Z up). So the block's axes in
the drawing are the columns of ``C_{B←O} = R_x(φ + λⱼ) R_z(ψⱼ) C_{Fⱼ←O}``, and the specific
force the model gives the block (eq. 1.1 at χ = 0) is ``C_{B←O}ᵀ (0, 0, G)``.

`stand_shapes` returns the drawing as `Shape` primitives in metres (`SHAPE_KEYS` name every one
the drawing can hold; the block and its axes only while a face is mounted); the stand-view node
turns them into ``visualization_msgs/Marker`` entries. Pure module: no rclpy.
"""

from dataclasses import dataclass, field
import math

import numpy as np
import numpy.typing as npt

from bacal_core.geometry import rot_x, rot_z
from bacal_core.model import face_rotation, Stand
from bacal_core.run.plan import FACES

Array = npt.NDArray[np.float64]

#: Frame id of every shape.
FRAME = 'stand'
#: Shape kinds (visualization_msgs Marker types of the same names).
KINDS = ('cube', 'cylinder', 'arrow', 'triangles', 'text')
#: Every shape key in drawing order; the block keys are absent while no face is mounted.
BLOCK_KEYS = ('block', 'block_x', 'block_y', 'block_z')
SHAPE_KEYS = ('base', 'axis', 'platter', 'index', 'bracket', 'face1', 'face2', 'face1_label',
              'face2_label', *BLOCK_KEYS, 'title')

#: Sizes [m]: platter radius and thickness, bracket face length and height, face plate
#: thickness, block edge, axis arrow length, gap between platter and bracket.
PLATTER_RADIUS, PLATTER_THICKNESS = 0.26, 0.03
FACE_LENGTH, FACE_HEIGHT, PLATE = 0.24, 0.16, 0.006
BLOCK_EDGE, AXIS_ARROW = 0.09, 0.14
GAP = 0.04

GREY = (0.55, 0.57, 0.6, 1.0)
DARK = (0.3, 0.31, 0.33, 1.0)
MOUNTED = (1.0, 0.55, 0.1, 1.0)
IDLE_FACE = (0.45, 0.55, 0.7, 1.0)
BLOCK = (0.95, 0.85, 0.35, 0.9)
WHITE = (1.0, 1.0, 1.0, 1.0)
AXIS_COLORS = ((0.9, 0.15, 0.15, 1.0), (0.15, 0.8, 0.2, 1.0), (0.2, 0.4, 1.0, 1.0))


@dataclass(frozen=True)
class Shape:
    """
    One primitive of the drawing, in the ``stand`` frame.

    Attributes
    ----------
    key : str
        One of `SHAPE_KEYS` (the marker namespace).
    kind : str
        One of `KINDS`.
    position : (3,) ndarray
        Origin of the shape [m].
    rotation : (3, 3) ndarray
        C_{stand←shape}: the shape's axes in the stand frame.
    scale : (3,) ndarray
        Box edges, cylinder diameters and height, arrow (shaft diameter, head diameter, head
        length), text height in z [m]; (1, 1, 1) for triangles.
    color : tuple of float
        RGBA in [0, 1].
    points : (N, 3) ndarray
        Arrow start and end, or triangle corners three by three, in the shape frame [m]; empty
        for the other kinds.
    text : str
        Text of a ``text`` shape.
    """

    key: str
    kind: str
    position: Array
    rotation: Array
    scale: Array
    color: tuple[float, float, float, float]
    points: Array = field(default_factory=lambda: np.zeros((0, 3)))
    text: str = ''

    def __post_init__(self) -> None:
        if self.key not in SHAPE_KEYS:
            raise ValueError(f'Shape.key must be one of {SHAPE_KEYS}, got {self.key!r}')
        if self.kind not in KINDS:
            raise ValueError(f'Shape.kind must be one of {KINDS}, got {self.kind!r}')

    @property
    def quaternion(self) -> Array:
        """Return the rotation as a unit quaternion, (x, y, z, w)."""
        return quaternion(self.rotation)


def quaternion(R: npt.ArrayLike) -> Array:
    """
    Return the unit quaternion of a rotation matrix, (x, y, z, w) with w >= 0.

    Parameters
    ----------
    R : (3, 3) array_like
        Rotation matrix C_{A←B}.

    Returns
    -------
    q : (4,) ndarray
        (x, y, z, w), the ROS ``geometry_msgs/Quaternion`` order.
    """
    m = np.asarray(R, dtype=float)
    t = np.trace(m)
    if t > 0.0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = np.array([(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s,
                      (m[1, 0] - m[0, 1]) / s, s / 4.0])
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + m[i, i] - m[j, j] - m[k, k], 0.0))
        q = np.zeros(4)
        q[i] = s / 4.0
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
        q[3] = (m[k, j] - m[j, k]) / s
    q /= np.linalg.norm(q)
    return -q if q[3] < 0.0 else q


def platter_rotation(phi: float, face: int, stand: Stand) -> Array:
    """Return C_{B←P} = R_x(φ + λⱼ) at table reading ``phi`` [rad] (λ = 0 with no face)."""
    level = stand.level(face) if face in FACES else 0.0
    return rot_x(phi + level)


def block_attitude(phi: float, face: int, stand: Stand,
                   C_face_block: npt.ArrayLike | None = None,
                   beta: npt.ArrayLike = (0.0, 0.0)) -> Array:
    """
    Return C_{B←O}: the block's axes in the stand frame at table reading ``phi``.

    Parameters
    ----------
    phi : float
        Table reading [rad].
    face : int
        Mounted face, 1 or 2.
    stand : Stand
        γ, Δ and the level readings λⱼ.
    C_face_block : (3, 3) array_like, optional
        C_{F₁←O} of the block on face 1 (an estimate's ``C_stand_block``); default the nominal
        seat, the identity.
    beta : (2,) array_like
        Face-2 errors β_x, β_y [rad] (with ``C_face_block`` from the same estimate).

    Returns
    -------
    C : (3, 3) ndarray
    """
    face = stand.check_face(face)
    C = np.eye(3) if C_face_block is None else np.asarray(C_face_block, dtype=float)
    C_face = face_rotation(face, C, np.zeros(3), beta)
    return platter_rotation(phi, face, stand) @ rot_z(stand.psi(face)) @ C_face


def _bracket(stand: Stand) -> tuple[Array, dict[int, Array], dict[int, Array]]:
    """Return the bracket's ridge and, per face, its trace and outer normal (platter frame).

    The ridge is the vertical edge where the faces meet; face 1 runs from it along −t₁, face 2
    along +t₂, so both outer normals are the faces' y_F.
    """
    trace = {j: rot_z(stand.psi(j))[:, 0] for j in FACES}
    normal = {j: rot_z(stand.psi(j))[:, 1] for j in FACES}
    ridge = np.array([GAP + FACE_LENGTH * trace[1][0],
                      FACE_LENGTH * trace[1][1] / 2.0, 0.0])
    return ridge, trace, normal


def _face_middle(face: int, ridge: Array, trace: dict[int, Array]) -> Array:
    sign = -1.0 if face == 1 else 1.0
    return ridge + sign * FACE_LENGTH / 2.0 * trace[face]


def _prism(ridge: Array, trace: dict[int, Array]) -> Array:
    """Return the bracket prism as triangles (both windings, so it shows from every side)."""
    corners = [ridge, ridge - FACE_LENGTH * trace[1], ridge + FACE_LENGTH * trace[2]]
    up = np.array([0.0, 0.0, FACE_HEIGHT / 2.0])
    top = [c + up for c in corners]
    bottom = [c - up for c in corners]
    tris = [top, bottom[::-1]]
    for a in range(3):
        b = (a + 1) % 3
        tris += [[bottom[a], bottom[b], top[b]], [bottom[a], top[b], top[a]]]
    tris += [t[::-1] for t in tris]
    return np.array([p for t in tris for p in t])


def stand_shapes(phi: float | None, face: int, stand: Stand,
                 C_face_block: npt.ArrayLike | None = None,
                 beta: npt.ArrayLike = (0.0, 0.0)) -> list[Shape]:
    """
    Return the drawing of the stand at table reading ``phi`` with ``face`` mounted.

    Parameters
    ----------
    phi : float or None
        Table reading [rad]; None before the first reading (drawn at 0, said in the title).
    face : int
        Mounted face: 1, 2, or 0 for none (no block drawn).
    stand : Stand
    C_face_block, beta : optional
        As for `block_attitude`.

    Returns
    -------
    list of Shape
        In `SHAPE_KEYS` order.
    """
    eye = np.eye(3)
    angle = 0.0 if phi is None else float(phi)
    C_bp = platter_rotation(angle, face, stand)
    ridge, trace, normal = _bracket(stand)
    shapes = [
        Shape('base', 'cube', np.array([-0.1, 0.0, -0.4]), eye, np.array([0.14, 0.36, 0.22]),
              DARK),
        Shape('axis', 'arrow', np.zeros(3), eye, np.array([0.012, 0.03, 0.04]), WHITE,
              points=np.array([[-0.25, 0.0, 0.0], [0.5, 0.0, 0.0]])),
        Shape('platter', 'cylinder', C_bp @ np.array([-PLATTER_THICKNESS / 2.0, 0.0, 0.0]),
              C_bp @ np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]),
              np.array([2 * PLATTER_RADIUS, 2 * PLATTER_RADIUS, PLATTER_THICKNESS]), GREY),
        Shape('index', 'cube', C_bp @ np.array([0.0, 0.0, PLATTER_RADIUS - 0.02]), C_bp,
              np.array([0.012, 0.03, 0.04]), MOUNTED),
        Shape('bracket', 'triangles', np.zeros(3), C_bp, np.ones(3), GREY,
              points=_prism(ridge, trace)),
    ]
    for j in FACES:
        middle = _face_middle(j, ridge, trace)
        shapes.append(Shape(f'face{j}', 'cube', C_bp @ (middle + PLATE / 2.0 * normal[j]),
                            C_bp @ rot_z(stand.psi(j)),
                            np.array([FACE_LENGTH, PLATE, FACE_HEIGHT]),
                            MOUNTED if j == face else IDLE_FACE))
    for j in FACES:
        middle = _face_middle(j, ridge, trace)
        where = middle + 0.06 * normal[j] + np.array([0.0, 0.0, FACE_HEIGHT / 2.0 + 0.03])
        shapes.append(Shape(f'face{j}_label', 'text', C_bp @ where, eye,
                            np.array([0.0, 0.0, 0.04]), WHITE, text=f'face {j}'))
    if face in FACES:
        C_bo = block_attitude(angle, face, stand, C_face_block, beta)
        middle = _face_middle(face, ridge, trace)
        centre = C_bp @ (middle + (PLATE + BLOCK_EDGE / 2.0) * normal[face])
        shapes.append(Shape('block', 'cube', centre, C_bo, np.full(3, BLOCK_EDGE), BLOCK))
        for k, key in enumerate(BLOCK_KEYS[1:]):
            shapes.append(Shape(key, 'arrow', centre, eye, np.array([0.008, 0.018, 0.025]),
                                AXIS_COLORS[k],
                                points=np.array([np.zeros(3), AXIS_ARROW * C_bo[:, k]])))
    reading = 'no table reading yet' if phi is None else f'φ = {math.degrees(angle):.4f}°'
    mounted = f'face {face} mounted' if face in FACES else 'no face mounted'
    shapes.append(Shape('title', 'text', np.array([0.0, 0.0, PLATTER_RADIUS + 0.12]), eye,
                        np.array([0.0, 0.0, 0.05]), WHITE, text=f'{reading}, {mounted}'))
    return shapes
