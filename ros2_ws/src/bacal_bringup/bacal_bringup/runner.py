"""``./bacal run --config stand.yaml``: a calibration run on the real stand.

Starts the same graph as the demo (recorder, turntable driver, accelerometer driver, estimator)
on the real serial ports, with the system clock. The operator is guided on the terminal:

1. mount the block on face 1, level face 3, type the level reading λ₁ (arcsec);
2. turn the table to each angle the progress view names (manual table), or let the estimator
   send the targets (``--drive``: its ``drive_table``, for a motorised table in remote mode); the
   estimator waits for the table to arrive and settle, then averages;
3. when face 1 is complete: the runner publishes face 0, asks for the re-mount on face 2 and
   the level reading λ₂, then publishes face 2;
4. when the estimator publishes the calibration: the graph stops (recorder last) and the report
   is written.

The level readings go to the estimator's ``level_arcsec`` parameter and the face to the face
node's ``face`` parameter (which publishes it, latched, on ``/bacal/run/face``), both through
the ``rcl_interfaces/srv/SetParameters`` service. Ctrl-C stops every process, the recorder
last, and keeps the recording.

A table with a display only (stand file: turntable ``protocol: bacal-display/1``) is read by the
operator: the runner asks for the displayed reading before the mount, when the table is set at
each position and when its averaging has ended, and writes each one into the pty the driver
reads (`bacal_bringup.display_table`).
"""

import argparse
from contextlib import nullcontext
import math
from pathlib import Path
import shutil
import sys
import time
from typing import Callable

from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.client import Client
from rclpy.executors import ExternalShutdownException
import yaml

from bacal_bringup.display_table import (ask_reading, display_tolerance, DisplayTableError,
                                         PORT_NAME, ReadingPort, ReadingPrompts)
from bacal_bringup.face_node import face_request, SERVICE as FACE_SERVICE
from bacal_bringup.graph import (ACTIVATION_TIMEOUT_S, DATA_LISTENERS, DRIVER_NODES, live_view,
                                 stand_graph)
from bacal_bringup.progress import ProgressView
from bacal_bringup.session import RunSession, SessionError, shipped_driver_configs, STOP
from bacal_core.run import topics
from bacal_core.run.session import NOT_ACCEPTED_EXIT, not_accepted_line, not_accepted_reasons
from bacal_core.run.status import RunStatus
from bacal_core.tools.cli import ArgumentParser
from bacal_recording import foxglove_server

ESTIMATOR_NODE = '/bacal_estimator'


def parse_level(text: str) -> float:
    """Parse a level reading typed by the operator (arcsec); ValueError says what is wrong."""
    try:
        value = float(text.strip().replace(',', '.'))
    except ValueError:
        raise ValueError(f'{text.strip()!r} is not a number of arcseconds') from None
    if not math.isfinite(value) or abs(value) > 3600.0:
        raise ValueError(f'{value:g} arcsec is not a level reading (|λ| ≤ 3600″ expected)')
    return value


def ask_level(face: int, ask: Callable[[str], str] = input) -> float:
    """Ask for λ of ``face`` until the operator types a valid reading."""
    while True:
        text = ask(f'Level reading of face 3 with the block on face {face}, λ{face} in arcsec: ')
        try:
            return parse_level(text)
        except ValueError as exc:
            print(f'  {exc}; try again')


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = ArgumentParser(prog='run', description=__doc__.splitlines()[0])
    parser.add_argument('--config', type=Path, required=True, metavar='STAND.yaml',
                        help='stand parameter file (docs/interface.md §2), read by every node')
    parser.add_argument('--output', type=Path, default=None, metavar='DIR',
                        help='run directory (default ./runs/<UTC date-time>)')
    parser.add_argument('--turntable-port', default=None, metavar='PORT',
                        help='serial port of the table (default: the port in the config)')
    parser.add_argument('--accel-port', default=None, metavar='PORT',
                        help='serial port of the block electronics (default: from the config)')
    parser.add_argument('--drive', action='store_true',
                        help='motorised table: the estimator sends each next angle on '
                             '/bacal/turntable/target (its drive_table parameter)')
    parser.add_argument('--timeout', type=float, default=8 * 3600.0, metavar='S',
                        help='give up after S seconds (default 8 h, the stability window)')
    parser.add_argument('--link-timeout', type=float, default=30.0, metavar='S',
                        help='end the run when a driver has published no data S seconds after '
                             'activation, naming its link state (default 30)')
    foxglove_server.add_option(parser)
    return parser.parse_args(argv)


class Operator:
    """Terminal prompts and the face / level / target messages of a hardware run."""

    def __init__(self, session: RunSession, ask: Callable[[str], str] = input,
                 readings: ReadingPort | None = None) -> None:
        self.session = session
        self.ask = ask
        self.readings = readings
        self.prompts = ReadingPrompts()
        self.params = session.node.create_client(SetParameters,
                                                 f'{ESTIMATOR_NODE}/set_parameters')
        self.face_owner = session.node.create_client(SetParameters, FACE_SERVICE)
        self.levels = [math.nan, math.nan]
        self.face = 0

    def publish_face(self, face: int) -> None:
        """Set the face on the face node, which publishes it on /bacal/run/face (latched)."""
        self.face = face
        self._set(self.face_owner, face_request(face), f'face {face}')
        self.session.view.message(f'face {face} published on {topics.FACE}')

    def set_level(self, face: int, value: float) -> None:
        """Set λ of ``face`` in the estimator's ``level_arcsec`` [λ₁, λ₂]."""
        self.levels[face - 1] = value
        known = [0.0 if math.isnan(v) else v for v in self.levels]
        request = SetParameters.Request()
        request.parameters = [Parameter(name='level_arcsec', value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=known))]
        self._set(self.params, request, f'level_arcsec={known}')
        self.session.view.message(f'level_arcsec set to {known} on {ESTIMATOR_NODE}')

    def _set(self, client: Client, request: SetParameters.Request, what: str) -> None:
        """Call a node's ``set_parameters`` within 30 s; SessionError unless it accepts."""
        node = client.srv_name.rsplit('/', 1)[0]
        deadline = time.monotonic() + 30.0
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                raise SessionError(f'{client.srv_name} is not available; is {node} running?')
            self.session.spin(0.1)
        future = client.call_async(request)
        while not future.done():
            if time.monotonic() > deadline:
                raise SessionError(f'{node} did not answer set_parameters')
            self.session.spin(0.05)
        result = future.result().results[0]
        if not result.successful:
            raise SessionError(f'{node} rejected {what}: {result.reason}')

    def mount(self, face: int) -> None:
        """Guide the (re-)mount on ``face``: level reading, parameter, face message."""
        if self.face != 0:
            self.publish_face(0)
        self.ask(f'Mount the block on face {face}, level face 3 with the bubble level, then '
                 'press Enter: ')
        self.set_level(face, ask_level(face, self.ask))
        self.publish_face(face)

    def follow(self, status: RunStatus) -> None:
        """React to a status: the next face when one is done, a display-only table's reading."""
        if status.face_request not in (None, 0, self.face) and status.face == self.face:
            self.mount(int(status.face_request))
        elif self.readings is not None:
            prompt = self.prompts.prompt(status, self.face)
            if prompt is not None:
                self.readings.send(ask_reading(prompt, self.ask))


def run(args: argparse.Namespace) -> int:
    if not args.config.is_file():
        raise SessionError(f'stand configuration {args.config} does not exist')
    try:
        data = yaml.safe_load(args.config.read_text())
    except yaml.YAMLError as exc:
        raise SessionError(f'{args.config} is not valid YAML: {exc}') from None
    try:
        tolerance = display_tolerance(args.config, data)
    except DisplayTableError as exc:
        raise SessionError(str(exc)) from None
    shipped = shipped_driver_configs()
    out = (args.output or Path('runs') / time.strftime('%Y%m%dT%H%M%SZ', time.gmtime()))
    out = out.resolve()
    if (out / 'recording').exists():
        raise SessionError(f'{out / "recording"} exists already; choose another --output')
    out.mkdir(parents=True, exist_ok=True)
    view = ProgressView(sys.stdout, tty=sys.stdout.isatty(),
                        width=shutil.get_terminal_size((100, 24)).columns)
    typed = tolerance is not None and args.turntable_port is None
    readings = ReadingPort(out / PORT_NAME) if typed else None
    table_port = args.turntable_port if readings is None else str(readings.link)
    with RunSession(out, view) as session, readings or nullcontext():
        view.message(f'bacal run: ROS_DOMAIN_ID={session.domain_id}, output {out}')
        if args.foxglove:
            session.start(live_view(args.foxglove, use_sim_time=False))
            view.message(f'Foxglove: open ws://{args.foxglove} in the Foxglove app')
        for command in stand_graph(args.config.resolve(), out, table_port,
                                   args.accel_port, use_sim_time=False,
                                   estimator_parameters={'drive_table': bool(args.drive)},
                                   driver_configs=shipped):
            session.start(command)
        session.activate_drivers(DRIVER_NODES, timeout=ACTIVATION_TIMEOUT_S,
                                 listeners=DATA_LISTENERS)
        if readings is not None:
            view.message(f'display-only table: the readings typed here go to {readings.link}; '
                         f'a dwell whose two readings differ by more than {tolerance:g} arcsec '
                         'is repeated')
            readings.send(ask_reading('Type the reading the table display shows now (degrees, '
                                      'or degrees minutes seconds): '))
        session.wait_for_data(timeout=args.link_timeout)
        operator = Operator(session, readings=readings)
        operator.mount(1)
        deadline = time.monotonic() + args.timeout
        while session.result_text is None or not (out / 'calibration.yaml').is_file():
            if time.monotonic() > deadline:
                raise SessionError(f'no calibration within {args.timeout:g} s')
            session.spin(0.2)
            if view.last is not None:
                operator.follow(view.last)
        session.stop_graph()
        written = session.write_report()
        session.list_outputs(written[0])
        reasons = not_accepted_reasons(session.result_text or '')
    if reasons:
        print(f'run: {not_accepted_line(reasons)}', file=sys.stderr)
        return NOT_ACCEPTED_EXIT
    return 0


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    STOP.install()
    try:
        return run(args)
    except SessionError as exc:
        print(f'run: {exc}', file=sys.stderr)
        return exc.exit_code
    except (KeyboardInterrupt, ExternalShutdownException, EOFError):
        print('run: interrupted; every process stopped, the recording is kept', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
