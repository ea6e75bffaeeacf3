"""Operator tool: tell the graph on which face of the bracket the block is mounted.

``ros2 run bacal_bringup set_face 2`` sets the ``face`` parameter of the graph's face node
(``/bacal_face``, ``bacal_bringup.face_node``), which publishes 2 on ``/bacal/run/face``
(transient-local, depth 1, as the contract fixes) and keeps it for every late joiner; the tool
exits once the node accepted the face. 0 means the block is off the bracket (re-mounting); data
recorded while 0 is never used. Without a running face node it fails with one line.
"""

import argparse
import sys
import time

from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.task import Future

from bacal_bringup.face_node import face_request, SERVICE
from bacal_core.run import topics
from bacal_core.tools.cli import ArgumentParser
from bacal_ros.main import run_node

#: Exit status when a signal ends the wait before the face was set.
EXIT_INTERRUPTED = 130


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = ArgumentParser(prog='set_face', description=__doc__.splitlines()[0])
    parser.add_argument('face', type=int, choices=(0, 1, 2),
                        help='1 or 2: mounted on that face and ready; 0: not mounted')
    parser.add_argument('--wait', type=float, default=10.0, metavar='S',
                        help='seconds to wait for the face node to answer (default 10)')
    return parser.parse_args(argv)


class FaceSetter(Node):
    """Sets the face node's ``face`` once its parameter service is up.

    Parameters
    ----------
    face : int
        0, 1 or 2.
    wait : float
        Wall seconds for the whole exchange.
    """

    def __init__(self, face: int, wait: float) -> None:
        super().__init__('bacal_set_face')
        self.face = face
        self.wait = wait
        self.client = self.create_client(SetParameters, SERVICE)
        self.deadline = time.monotonic() + wait
        self.future: Future | None = None
        self.status: int | None = None
        self.create_timer(0.05, self._step)

    def _step(self) -> None:
        if self.status is not None:
            return
        if self.future is None and self.client.service_is_ready():
            self.future = self.client.call_async(face_request(self.face))
        if self.future is not None and self.future.done():
            result = self.future.result().results[0]
            if result.successful:
                count = self.count_subscribers(topics.FACE)
                print(f'face {self.face} set on {topics.FACE_OWNER}: published on '
                      f'{topics.FACE} (latched; {count} subscriber(s) now)')
                self.status = 0
            else:
                self._fail(f'{topics.FACE_OWNER} refused face {self.face}: {result.reason}')
        elif time.monotonic() > self.deadline:
            if self.future is None:
                self._fail(f'no face node: {SERVICE} not available within {self.wait:g} s; '
                           'is the graph running on this ROS_DOMAIN_ID?')
            else:
                self._fail(f'{topics.FACE_OWNER} did not answer within {self.wait:g} s')

    def _fail(self, message: str) -> None:
        print(f'set_face: {message}', file=sys.stderr)
        self.status = 1

    def done(self) -> bool:
        """Tell whether the face was set or the wait is over."""
        return self.status is not None

    def exit_status(self) -> int:
        """Return 0 when set, 1 when refused or not answered within the wait."""
        return EXIT_INTERRUPTED if self.status is None else self.status


def main(argv: list[str] | None = None) -> int:
    """Set the face: status 0, 1 when no face node accepted it, 130 after a signal."""
    args = parse_args(sys.argv[1:] if argv is None else argv)
    return run_node('set_face', lambda: FaceSetter(args.face, args.wait),
                    done=FaceSetter.done, status=FaceSetter.exit_status,
                    signal_status=EXIT_INTERRUPTED)


if __name__ == '__main__':
    sys.exit(main())
