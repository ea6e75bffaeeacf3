"""Stand view: the stand in 3D on ``/bacal/view/stand`` for Foxglove's 3D panel or RViz.

``ros2 run bacal_bringup stand_view`` (node ``bacal_stand_view``, part of every run's graph)
listens to ``/bacal/turntable/angle`` (best effort: it only draws) and ``/bacal/run/face`` and
publishes a ``visualization_msgs/MarkerArray`` in the frame ``stand`` (transient-local, depth
1): the table base and axis, the platter with its index mark, the bracket with both faces (the
mounted one highlighted), the block on the mounted face with its x/y/z axes as red, green and
blue arrows, and a title with the reading. The geometry is ``bacal_core.run.stand_view``; γ, Δ
and the level readings come from the estimator's stand parameter files (``stand_params_files``;
a bad file ends the node with status 2 and one line, like a bad parameter). A new picture goes
out at most every ``min_period_s`` of wall time, and only when the face changed or the table
turned by ``min_change_deg`` since the last one, so a still table costs nothing and the
recording stays small.
"""

import math
from pathlib import Path
import sys
from typing import Any

from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import Point
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, UInt8
from visualization_msgs.msg import Marker, MarkerArray

from bacal_core.model import Stand
from bacal_core.run import topics
from bacal_core.run.config import load_parameter_file, SPECS
from bacal_core.run.stand_view import BLOCK_KEYS, FRAME, Shape, stand_shapes
from bacal_core.spec import ParameterSpec
from bacal_core.units import ARCSEC
from bacal_ros.main import run_node
from bacal_ros.params import declare
from bacal_ros.qos import LATCHED, VIEW

NODE_NAME = 'bacal_stand_view'
PARAMETERS = (
    ParameterSpec('stand_params_files', 'string_array', None, 'the stand parameter files the '
                  'estimator reads, in its order (gamma_deg, delta_arcsec, level_arcsec are '
                  'taken from them); unset: the nominal stand, gamma 45 deg', required=False),
    ParameterSpec('min_period_s', 'double', 0.1, 'shortest wall time between two pictures, s',
                  unit='s', low=0.01, high=60.0),
    ParameterSpec('min_change_deg', 'double', 0.01, 'table turn that makes a new picture, deg',
                  unit='deg', low=0.0, high=10.0),
)
MARKER_TYPES = {'cube': Marker.CUBE, 'cylinder': Marker.CYLINDER, 'arrow': Marker.ARROW,
                'triangles': Marker.TRIANGLE_LIST, 'text': Marker.TEXT_VIEW_FACING}


def marker(shape: Shape, stamp: TimeMsg) -> Marker:
    """Return the marker of one shape (namespace = its key, id 0)."""
    m = Marker(ns=shape.key, id=0, type=MARKER_TYPES[shape.kind], action=Marker.ADD,
               text=shape.text)
    m.header.frame_id = FRAME
    m.header.stamp = stamp
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in shape.position)
    q = shape.quaternion
    m.pose.orientation.x, m.pose.orientation.y = float(q[0]), float(q[1])
    m.pose.orientation.z, m.pose.orientation.w = float(q[2]), float(q[3])
    m.scale.x, m.scale.y, m.scale.z = (float(v) for v in shape.scale)
    m.color = ColorRGBA(r=shape.color[0], g=shape.color[1], b=shape.color[2], a=shape.color[3])
    m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in shape.points]
    return m


def markers(shapes: list[Shape], stamp: TimeMsg) -> MarkerArray:
    """Return the drawing: every shape added, the block's markers deleted when it is absent."""
    out = MarkerArray(markers=[marker(s, stamp) for s in shapes])
    present = {s.key for s in shapes}
    for key in BLOCK_KEYS:
        if key not in present:
            gone = Marker(ns=key, id=0, action=Marker.DELETE)
            gone.header.frame_id = FRAME
            gone.header.stamp = stamp
            out.markers.append(gone)
    return out


def stand_of(params_files: list[str]) -> Stand:
    """Return the drawn stand: γ, Δ and λ of the estimator's parameter files (later wins)."""
    values: dict[str, Any] = {}
    for path in params_files:
        values.update(load_parameter_file(Path(path)))
    return Stand(gamma=math.radians(values.get('gamma_deg', SPECS['gamma_deg'].default)),
                 delta=values.get('delta_arcsec', 0.0) * ARCSEC,
                 lambdas=tuple(v * ARCSEC for v in values.get('level_arcsec', (0.0, 0.0))))


class StandViewNode(Node):
    """Draws the stand at the latest table reading and mounted face."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        values = declare(self, PARAMETERS)
        self.stand = stand_of(values['stand_params_files'] or [])
        self.min_change = math.radians(values['min_change_deg'])
        self.phi: float | None = None
        self.face = 0
        self.stamp = self.get_clock().now().to_msg()
        self._drawn: tuple[int, float | None] | None = None
        self.pictures = 0
        self.publisher = self.create_publisher(MarkerArray, topics.STAND_VIEW, LATCHED)
        self.create_subscription(JointState, topics.ANGLE, self._on_angle, VIEW)
        self.create_subscription(UInt8, topics.FACE, self._on_face, LATCHED)
        self.create_timer(values['min_period_s'], self._draw,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._draw()

    def _on_angle(self, msg: JointState) -> None:
        if msg.position and math.isfinite(msg.position[0]):
            self.phi = float(msg.position[0])
            self.stamp = msg.header.stamp

    def _on_face(self, msg: UInt8) -> None:
        self.face = int(msg.data)

    def _draw(self) -> None:
        if self._drawn is not None:
            face, phi = self._drawn
            if face == self.face and (phi == self.phi or (
                    phi is not None and self.phi is not None
                    and abs(self.phi - phi) < self.min_change)):
                return
        self._drawn = (self.face, self.phi)
        self.publisher.publish(markers(stand_shapes(self.phi, self.face, self.stand),
                                       self.stamp))
        self.pictures += 1


def main(args: list[str] | None = None) -> int:
    """Draw the stand until a signal: status 0, 2 for a bad parameter."""
    return run_node('stand_view', StandViewNode, args)


if __name__ == '__main__':
    sys.exit(main())
