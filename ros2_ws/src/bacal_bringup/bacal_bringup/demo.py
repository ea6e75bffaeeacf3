"""``./bacal demo``: a full two-face calibration on the virtual stand, from one command.

Starts the virtual stand (device emulators on pseudo-terminals, ``/clock``, the simulated
operator who turns the table and re-mounts the block) and the whole graph as separate processes:
recorder, turntable driver, accelerometer driver and estimator, the drivers talking to the
virtual devices over the ptys. It shows the progress while the plan runs, waits for the
estimator's calibration, stops the graph (the recorder last) and writes the report. It leaves
``DIR/recording/``, ``DIR/calibration.yaml``, ``DIR/report.html`` (+ ``report.md``),
``DIR/truth.yaml`` and ``DIR/logs/<process>.log``.

Ctrl-C stops every process cleanly, the recorder last, and keeps the recording.
ROS_DOMAIN_ID: the one in the environment if set, else a free one (leased, 101..199).
"""

import argparse
import math
from pathlib import Path
import shutil
import sys
import time

from rclpy.executors import ExternalShutdownException

from bacal_bringup.graph import (ACTIVATION_TIMEOUT_S, DATA_LISTENERS, demo_graph, DRIVER_NODES,
                                 live_view, virtual_stand, VIRTUAL_STAND_FILE,
                                 VirtualStandFiles)
from bacal_bringup.progress import ProgressView
from bacal_bringup.session import RunSession, SessionError, shipped_driver_configs, STOP
from bacal_core.run.session import NOT_ACCEPTED_EXIT, not_accepted_line, not_accepted_reasons
from bacal_core.tools.cli import ArgumentParser
from bacal_recording import foxglove_server

DEFAULT_SPEED = 40.0


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = ArgumentParser(prog='demo', description=__doc__.splitlines()[0])
    parser.add_argument('--output', type=Path, default=None, metavar='DIR',
                        help='run directory, must not hold a recording (default '
                             './demo-output/<UTC date-time>)')
    parser.add_argument('--scenario', default=None, metavar='FILE',
                        help='virtual-stand scenario (bacal-scenario/1): a YAML file or the name '
                             'of a shipped one (default, short); default: default')
    parser.add_argument('--speed', type=float, default=DEFAULT_SPEED, metavar='N',
                        help=f'simulated seconds per wall second (default {DEFAULT_SPEED:g})')
    parser.add_argument('--timeout', type=float, default=1800.0, metavar='S',
                        help='give up after S wall seconds (default 1800)')
    foxglove_server.add_option(parser)
    args = parser.parse_args(argv)
    if not (math.isfinite(args.speed) and args.speed > 0):
        parser.error(f'--speed must be > 0, got {args.speed:g}')
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        parser.error(f'--timeout must be > 0, got {args.timeout:g}')
    return args


def scenario_file(name: str | None) -> Path:
    """Return a scenario path: a file, or the name of one shipped with bacal_sim (``short``)."""
    if name is not None and (name.endswith(('.yaml', '.yml')) or '/' in name):
        return Path(name).resolve()
    from ament_index_python.packages import get_package_share_directory
    share = Path(get_package_share_directory('bacal_sim')) / 'scenarios'
    return share / f'{name or "default"}.yaml'


def virtual_stand_file() -> Path:
    """Return the installed ``virtual_stand.yaml``: the virtual stand's stand parameters."""
    from ament_index_python.packages import get_package_share_directory
    path = Path(get_package_share_directory('bacal_bringup')) / 'config' / VIRTUAL_STAND_FILE
    if not path.is_file():
        raise SessionError(f'{path} is not installed; run ./bacal build')
    return path


def run_demo(args: argparse.Namespace) -> int:
    out = (args.output or Path('demo-output') / time.strftime('%Y%m%dT%H%M%SZ', time.gmtime()))
    out = out.resolve()
    args.output = out
    scenario = scenario_file(args.scenario)
    if not scenario.is_file():
        raise SessionError(f'scenario {scenario} does not exist')
    if (out / 'recording').exists():
        raise SessionError(f'{out / "recording"} exists already; choose another --output or '
                           'remove it')
    out.mkdir(parents=True, exist_ok=True)
    tty = sys.stdout.isatty()
    view = ProgressView(sys.stdout, tty=tty, width=shutil.get_terminal_size((100, 24)).columns,
                        speed=args.speed)
    with RunSession(out, view) as session:
        view.message(f'bacal demo: ROS_DOMAIN_ID={session.domain_id}, speed {args.speed:g}x, '
                     f'scenario {scenario}, output {out}')
        if args.foxglove:
            session.start(live_view(args.foxglove, use_sim_time=True))
            view.message(f'Foxglove: open ws://{args.foxglove} in the Foxglove app')
        session.start(virtual_stand(scenario, args.speed, out, virtual_stand_file()))
        files = VirtualStandFiles.of(out)
        session.wait_for_paths(files.waited_for(), timeout=60.0)
        for command in demo_graph(out, shipped_driver_configs()):
            session.start(command)
        session.activate_drivers(DRIVER_NODES, timeout=ACTIVATION_TIMEOUT_S,
                                 listeners=DATA_LISTENERS)
        t0 = time.monotonic()
        session.wait_for_calibration(timeout=args.timeout)
        wall = time.monotonic() - t0
        session.stop_graph()
        truth = files.truth
        if not truth.is_file():
            view.message(f'warning: the virtual stand wrote no truth ({truth}); the report '
                         'cannot compare the estimate with it')
        written = session.write_report(truth=truth if truth.is_file() else None)
        view.message(f'bacal demo: calibration done in {wall:.0f} s wall time')
        session.list_outputs(written[0], truth=truth)
        reasons = not_accepted_reasons(session.result_text or '')
    if reasons:
        print(f'demo: {not_accepted_line(reasons)}', file=sys.stderr)
        return NOT_ACCEPTED_EXIT
    return 0


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    STOP.install()
    try:
        return run_demo(args)
    except SessionError as exc:
        print(f'demo: {exc}', file=sys.stderr)
        return exc.exit_code
    except (KeyboardInterrupt, ExternalShutdownException):
        where = '' if args.output is None else f' in {args.output / "recording"}'
        print(f'demo: interrupted; every process stopped, the recording is kept{where}',
              file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
