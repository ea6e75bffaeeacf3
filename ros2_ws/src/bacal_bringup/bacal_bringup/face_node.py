"""Face node: the long-lived owner of ``/bacal/run/face``, so the face outlives who set it.

``ros2 run bacal_bringup face`` (node ``bacal_face``, part of every run's graph) holds the
transient-local publisher of ``/bacal/run/face`` (``std_msgs/UInt8``, depth 1, as the contract
fixes) and the integer parameter ``face``: setting it — ``ros2 run bacal_bringup set_face N``,
``ros2 param set /bacal_face face N``, the runner's operator prompts, the virtual stand's
simulated operator — publishes the new face. The recorder, a restarted estimator or a monitor
started later get the last face from the publisher's history. Nothing is published before the
face is first set (``-p face:=N`` at start sets it at once).
"""

import sys

from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import UInt8

from bacal_core.run import topics
from bacal_core.spec import ParameterSpec
from bacal_ros.main import run_node
from bacal_ros.params import declare
from bacal_ros.qos import LATCHED

#: The node name (``topics.FACE_OWNER`` without the slash).
NODE_NAME = topics.FACE_OWNER.lstrip('/')
#: The service that sets the face (``rcl_interfaces/srv/SetParameters`` of the node).
SERVICE = f'{topics.FACE_OWNER}/set_parameters'
PARAMETERS = (
    ParameterSpec('face', 'integer', None, '1 or 2: the block is mounted on that face and '
                  'ready; 0: not mounted; unset until the operator first tells it',
                  low=0, high=2, read_only=False, required=False),
)


def face_request(face: int) -> SetParameters.Request:
    """Return the request that sets the face node's ``face`` to ``face`` (0, 1 or 2)."""
    request = SetParameters.Request()
    request.parameters = [ParameterMsg(name='face', value=ParameterValue(
        type=ParameterType.PARAMETER_INTEGER, integer_value=int(face)))]
    return request


class FaceNode(Node):
    """Publishes ``face`` on ``/bacal/run/face`` each time the parameter is set."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.publisher = self.create_publisher(UInt8, topics.FACE, LATCHED)
        face = declare(self, PARAMETERS)['face']
        self.add_post_set_parameters_callback(self._on_set)
        if face is not None:
            self._publish(int(face))

    def _on_set(self, parameters: list[Parameter]) -> None:
        for parameter in parameters:
            if parameter.name == 'face' and parameter.value is not None:
                self._publish(int(parameter.value))

    def _publish(self, face: int) -> None:
        self.publisher.publish(UInt8(data=face))
        self.get_logger().info(f'face {face} published on {topics.FACE}'
                               + (' (not mounted)' if face == 0 else ''))


def main(args: list[str] | None = None) -> int:
    """Own the face until a signal: status 0, 2 for a bad ``face`` given at start."""
    return run_node('face', FaceNode, args)


if __name__ == '__main__':
    sys.exit(main())
