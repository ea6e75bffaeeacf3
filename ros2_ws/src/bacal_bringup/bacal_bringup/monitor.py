"""``./bacal monitor``: a terminal monitor of any run, live on the graph (demo or stand).

Shows ``/bacal/run/status`` as the in-place progress view (one line per event when stdout is
not a TTY), announces each calibration published on ``/bacal/estimator/result`` and prints
driver errors and warnings from ``/diagnostics`` as event lines (each change of level once).
It only listens: it can be started and stopped at any time without disturbing the run.
"""

import argparse
import shutil
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
import yaml

from bacal_bringup.progress import parse_status, ProgressView, StatusError
from bacal_ros import main as ros_main


def _byte(level: int | bytes) -> int:
    return level[0] if isinstance(level, bytes) else int(level)


LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)
LEVELS = {_byte(DiagnosticStatus.OK): 'OK', _byte(DiagnosticStatus.WARN): 'WARN',
          _byte(DiagnosticStatus.ERROR): 'ERROR', _byte(DiagnosticStatus.STALE): 'STALE'}


def level_name(level: int | bytes) -> str:
    """Return the name of a DiagnosticStatus level (a byte in rclpy)."""
    value = _byte(level)
    return LEVELS.get(value, str(value))


class Monitor:
    """Subscriptions of the monitor; draws into a ProgressView."""

    def __init__(self, node, view: ProgressView) -> None:
        self.node = node
        self.view = view
        self.statuses = 0
        self.rejected = 0
        self.results = 0
        self._levels: dict[str, str] = {}
        node.create_subscription(String, '/bacal/run/status', self.on_status, LATCHED)
        node.create_subscription(String, '/bacal/estimator/result', self.on_result, LATCHED)
        node.create_subscription(DiagnosticArray, '/diagnostics', self.on_diagnostics, 10)

    def on_status(self, msg: String) -> None:
        try:
            status = parse_status(msg.data)
        except StatusError as exc:
            self.rejected += 1
            self.node.get_logger().warning(f'status message not shown ({self.rejected} so '
                                           f'far): {exc}', throttle_duration_sec=5.0)
            return
        self.statuses += 1
        self.view.update(status)

    def on_result(self, msg: String) -> None:
        self.results += 1
        try:
            doc = yaml.safe_load(msg.data)
            names = len(doc.get('parameters', {})) if isinstance(doc, dict) else 0
            what = f'{names} parameters'
        except yaml.YAMLError:
            what = 'not valid YAML'
        self.view.message(f'calibration published on /bacal/estimator/result ({what})')

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            level = level_name(status.level)
            if self._levels.get(status.name) != level:
                if level != 'OK' or status.name in self._levels:
                    self.view.message(f'{status.name}: {level} {status.message}')
                self._levels[status.name] = level


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='monitor', description=__doc__.splitlines()[0])
    parser.add_argument('--count', type=int, default=0, metavar='N',
                        help='exit after N status messages (0: until interrupted)')
    parser.add_argument('--timeout', type=float, default=0.0, metavar='S',
                        help='exit with status 1 if no status arrived within S s (0: wait)')
    parser.add_argument('--plain', action='store_true',
                        help='one line per event even on a TTY')
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    stop = ros_main.init()
    node = rclpy.create_node('bacal_monitor')
    view = ProgressView(sys.stdout, tty=sys.stdout.isatty() and not args.plain,
                        width=shutil.get_terminal_size((100, 24)).columns)
    monitor = Monitor(node, view)
    start = time.monotonic()

    def timed_out() -> bool:
        return args.timeout > 0 and monitor.statuses == 0 and \
            time.monotonic() - start > args.timeout

    def done() -> bool:
        return monitor.statuses >= args.count > 0 or timed_out()

    try:
        if not ros_main.spin_until_stopped(node, stop, done) and timed_out():
            print(f'monitor: no status on /bacal/run/status within {args.timeout:g} s; is a '
                  'run going on this ROS_DOMAIN_ID?', file=sys.stderr)
            return 1
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        view.close()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
