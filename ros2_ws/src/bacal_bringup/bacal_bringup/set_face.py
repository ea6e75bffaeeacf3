"""Operator tool: tell the graph on which face of the bracket the block is mounted.

``ros2 run bacal_bringup set_face 2`` publishes 2 on ``/bacal/run/face`` (transient-local, depth
1, as the contract fixes), waits until every matched subscriber has acknowledged it and exits.
0 means the block is off the bracket (re-mounting); data recorded while 0 is never used.
"""

import argparse
import sys
import time

from rclpy.duration import Duration
from rclpy.node import Node
from std_msgs.msg import UInt8

from bacal_core.run import topics
from bacal_ros.main import run_node
from bacal_ros.qos import LATCHED

#: Exit status when a signal ends the wait before the face was delivered.
EXIT_INTERRUPTED = 130
#: How often the node looks at the subscriber count and the acknowledgements, s.
POLL_S = 0.05


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='set_face', description=__doc__.splitlines()[0])
    parser.add_argument('face', type=int, choices=(0, 1, 2),
                        help='1 or 2: mounted on that face and ready; 0: not mounted')
    parser.add_argument('--wait', type=float, default=10.0, metavar='S',
                        help='seconds to wait for a subscriber to acknowledge (default 10)')
    parser.add_argument('--min-subscribers', type=int, default=1, metavar='N',
                        help='subscribers that must be matched before publishing (default 1)')
    return parser.parse_args(argv)


class FaceSetter(Node):
    """Publishes the face once enough subscribers matched, then waits for their acknowledgement.

    Parameters
    ----------
    face : int
        0, 1 or 2.
    wait : float
        Wall seconds for the whole exchange.
    min_subscribers : int
        Subscribers that must be matched before publishing.
    """

    def __init__(self, face: int, wait: float, min_subscribers: int) -> None:
        super().__init__('bacal_set_face')
        self.face = face
        self.wait = wait
        self.min_subscribers = min_subscribers
        self.publisher = self.create_publisher(UInt8, topics.FACE, LATCHED)
        self.deadline = time.monotonic() + wait
        self.matched = 0
        self.status: int | None = None
        self.create_timer(POLL_S, self._step)

    def _step(self) -> None:
        if self.status is not None:
            return
        now = time.monotonic()
        if not self.matched:
            count = self.publisher.get_subscription_count()
            if count >= self.min_subscribers:
                self.matched = count
                self.publisher.publish(UInt8(data=self.face))
                self.deadline = max(self.deadline, now + 0.1)
            elif now > self.deadline:
                self._fail(f'no subscriber on {topics.FACE} within {self.wait:g} s ({count} of '
                           f'{self.min_subscribers}); is the estimator running on this '
                           'ROS_DOMAIN_ID?')
            return
        if self.publisher.wait_for_all_acked(Duration(seconds=0)):
            print(f'face {self.face} delivered to {self.matched} subscriber(s)')
            self.status = 0
        elif now > self.deadline:
            self._fail(f'face {self.face} published but not acknowledged within '
                       f'{self.wait:g} s')

    def _fail(self, message: str) -> None:
        print(f'set_face: {message}', file=sys.stderr)
        self.status = 1

    def done(self) -> bool:
        """Tell whether the face was delivered or the wait is over."""
        return self.status is not None

    def exit_status(self) -> int:
        """Return 0 when delivered, 1 when not within the wait."""
        return EXIT_INTERRUPTED if self.status is None else self.status


def main(argv: list[str] | None = None) -> int:
    """Deliver the face: status 0, 1 when nobody acknowledged it, 130 after a signal."""
    args = parse_args(sys.argv[1:] if argv is None else argv)
    return run_node('set_face', lambda: FaceSetter(args.face, args.wait, args.min_subscribers),
                    done=FaceSetter.done, status=FaceSetter.exit_status,
                    signal_status=EXIT_INTERRUPTED)


if __name__ == '__main__':
    sys.exit(main())
