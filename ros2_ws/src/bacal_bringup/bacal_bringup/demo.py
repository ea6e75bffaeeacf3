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

from bacal_bringup.graph import NodeCommand, stand_graph, STOP_FIRST
from bacal_bringup.progress import ProgressView
from bacal_bringup.session import (DATA_LISTENERS, RunSession, SessionError,
                                   shipped_driver_configs, STOP)

DEFAULT_SPEED = 40.0


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='demo', description=__doc__.splitlines()[0])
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


def sim_command(scenario: Path, speed: float, out: Path) -> NodeCommand:
    """Return the virtual stand's command: ptys in ``out/tty``, truth to ``out/truth.yaml``."""
    return NodeCommand('virtual_stand', 'bacal_sim', 'virtual_stand',
                       extra_args=('--scenario', str(scenario), '--speed', repr(speed),
                                   '--tty-dir', str(out / 'tty'),
                                   '--truth-out', str(out / 'truth.yaml'),
                                   '--params-out', str(out / 'stand.yaml')),
                       stop_rank=STOP_FIRST)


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
        session.start(sim_command(scenario, args.speed, out))
        ports = session.wait_for_paths({'turntable': out / 'tty' / 'turntable',
                                        'accel': out / 'tty' / 'accel',
                                        'stand parameters': out / 'stand.yaml'}, timeout=60.0)
        for command in stand_graph(ports['stand parameters'], out,
                                   str(ports['turntable']), str(ports['accel']),
                                   use_sim_time=True, driver_configs=shipped_driver_configs()):
            session.start(command)
        session.activate_drivers(('turntable_driver', 'accel_driver'), timeout=60.0,
                                 listeners=DATA_LISTENERS)
        t0 = time.monotonic()
        session.wait_for_calibration(timeout=args.timeout)
        wall = time.monotonic() - t0
        session.stop_graph()
        truth = out / 'truth.yaml'
        if not truth.is_file():
            view.message(f'warning: the virtual stand wrote no truth ({truth}); the report '
                         'cannot compare the estimate with it')
        written = session.write_report(truth=truth if truth.is_file() else None)
        view.message(f'bacal demo: calibration done in {wall:.0f} s wall time')
        session.list_outputs(written[0], truth=truth)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    STOP.install()
    try:
        return run_demo(args)
    except SessionError as exc:
        print(f'demo: {exc}', file=sys.stderr)
        return 1
    except (KeyboardInterrupt, ExternalShutdownException):
        where = '' if args.output is None else f' in {args.output / "recording"}'
        print(f'demo: interrupted; every process stopped, the recording is kept{where}',
              file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
