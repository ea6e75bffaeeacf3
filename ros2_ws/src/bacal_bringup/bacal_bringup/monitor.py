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

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from std_msgs.msg import String
import yaml

from bacal_bringup.progress import ProgressView
from bacal_core.run import topics
from bacal_core.run.status import RunStatus, StatusError
from bacal_ros import diagnostics
from bacal_ros.main import run_node
from bacal_ros.qos import DIAGNOSTICS, LATCHED


def _byte(level: int | bytes) -> int:
    return level[0] if isinstance(level, bytes) else int(level)


LEVELS = {_byte(diagnostics.OK): 'OK', _byte(diagnostics.WARN): 'WARN',
          _byte(diagnostics.ERROR): 'ERROR', _byte(diagnostics.STALE): 'STALE'}


def level_name(level: int | bytes) -> str:
    """Return the name of a DiagnosticStatus level (a byte in rclpy)."""
    value = _byte(level)
    return LEVELS.get(value, str(value))


class Monitor(Node):
    """The monitor node: its subscriptions draw into a ProgressView.

    Parameters
    ----------
    view : ProgressView
        Where the status and the event lines go.
    count : int
        Done after this many status messages (0: never).
    timeout : float
        Done, with status 1, when no status arrived within this many wall seconds (0: wait).
    """

    def __init__(self, view: ProgressView, count: int = 0, timeout: float = 0.0) -> None:
        super().__init__('bacal_monitor')
        self.view = view
        self.count = count
        self.timeout = timeout
        self.started = time.monotonic()
        self.statuses = 0
        self.rejected = 0
        self.results = 0
        self._levels: dict[str, str] = {}
        self.create_subscription(String, topics.STATUS, self.on_status, LATCHED)
        self.create_subscription(String, topics.RESULT, self.on_result, LATCHED)
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self.on_diagnostics,
                                 DIAGNOSTICS)

    def on_status(self, msg: String) -> None:
        try:
            status = RunStatus.parse(msg.data)
        except StatusError as exc:
            self.rejected += 1
            self.get_logger().warning(f'status message not shown ({self.rejected} so '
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
        self.view.message(f'calibration published on {topics.RESULT} ({what})')

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            level = level_name(status.level)
            if self._levels.get(status.name) != level:
                if level != 'OK' or status.name in self._levels:
                    self.view.message(f'{status.name}: {level} {status.message}')
                self._levels[status.name] = level

    def timed_out(self) -> bool:
        """Tell whether the time-out passed without a status."""
        return self.timeout > 0 and self.statuses == 0 and \
            time.monotonic() - self.started > self.timeout

    def done(self) -> bool:
        """Tell whether the monitor has shown its ``count`` statuses or timed out."""
        return self.statuses >= self.count > 0 or self.timed_out()

    def exit_status(self) -> int:
        """Return 1 (with the line on stderr) after a time-out, else 0."""
        if self.timed_out():
            print(f'monitor: no status on {topics.STATUS} within {self.timeout:g} s; is a '
                  'run going on this ROS_DOMAIN_ID?', file=sys.stderr)
            return 1
        return 0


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
    view = ProgressView(sys.stdout, tty=sys.stdout.isatty() and not args.plain,
                        width=shutil.get_terminal_size((100, 24)).columns)
    return run_node('monitor', lambda: Monitor(view, args.count, args.timeout),
                    close=lambda node: view.close(), done=Monitor.done,
                    status=Monitor.exit_status)


if __name__ == '__main__':
    sys.exit(main())
