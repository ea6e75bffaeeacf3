r"""ROS 2 node ``virtual_stand``: the simulated stand on pseudo-terminals, its clock and operator.

The node runs :class:`bacal_sim.stand.VirtualStand` in a simulation thread paced by the wall
clock (simulated time = speed x wall time since the start), serves the turntable pty as soon as
the driver writes to it, writes accelerometer frames in batches, publishes ``/clock`` from
simulated time, and plays the operator: it reads ``/bacal/run/next_angle``,
``/bacal/run/face_request`` and the state in ``/bacal/run/status`` (when to read a display-only
table) and tells each face it mounts to the graph's face node
(``/bacal_face``, its ``face`` parameter, as ``set_face`` does), which publishes it on
``/bacal/run/face``; faces wait, in order, until that node is up. Drivers open
``<tty_dir>/turntable`` and ``<tty_dir>/accel``. The node itself runs on the system clock.

    ros2 run bacal_sim virtual_stand --scenario short --speed 30 --tty-dir /tmp/stand \\
        --truth-out /tmp/stand/truth.yaml --params-out /tmp/stand/stand.yaml --seed 1
"""

import argparse
from dataclasses import replace
import math
import os
from pathlib import Path
import queue
import select
import sys
import threading
import time

from ament_index_python.packages import get_package_share_directory
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.task import Future
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, String, UInt8

from bacal_core.files.yamlio import write_atomically
from bacal_core.run import topics
from bacal_core.run.config import load_parameter_file, StandConfigError
from bacal_core.run.status import RunStatus, StatusError
from bacal_core.spec import ParameterSpec
from bacal_ros import diagnostics
from bacal_ros.main import run_node
from bacal_ros.params import declare
from bacal_ros.qos import DIAGNOSTICS, LATCHED
from bacal_sim.scenario import load_scenario, ScenarioError
from bacal_sim.stand import SimClock, VirtualStand

#: The node's parameters; the command-line options give their values (``--ros-args -p``
#: overrides them).
PARAMETERS = (
    ParameterSpec('scenario', 'string', 'default', 'scenario YAML path or shipped scenario name'),
    ParameterSpec('speed', 'double', 1.0, 'simulated seconds per wall second', low=1e-3,
                  high=1000.0),
    ParameterSpec('tty_dir', 'string', '/tmp/bacal-stand',
                  'directory of the device symlinks turntable, accel'),
    ParameterSpec('truth_out', 'string', '', 'truth YAML file to write (empty: none)'),
    ParameterSpec('params_out', 'string', '',
                  'estimator stand parameter file to write (empty: none)'),
    ParameterSpec('params_base', 'string', '',
                  'stand parameter file whose values the written file completes (the '
                  "scenario's stand quantities and plan replace its own); empty: none"),
    ParameterSpec('seed', 'integer', 0, 'seed of every random draw', low=0, high=2 ** 31 - 1),
    ParameterSpec('clock_rate', 'double', 100.0, '/clock publications per wall second',
                  unit='Hz', low=1.0, high=1000.0),
    ParameterSpec('epoch', 'double', 1.7e9, '/clock value at the start of the simulation',
                  unit='s', low=0.0, high=4.0e9),
)
DEFAULTS = {spec.name: spec.default for spec in PARAMETERS}
#: How often the faces the operator announced are handed to the face node, wall s.
FACE_POLL_S = 0.05
#: Wall seconds a face may wait for the face node before a warning (and between warnings).
FACE_WAIT_WARN_S = 10.0


def scenario_path(name: str) -> Path:
    """Return the scenario file for a path or the name of a shipped scenario (``short``)."""
    path = Path(name)
    if path.suffix in ('.yaml', '.yml') or os.sep in name:
        return path
    share = Path(get_package_share_directory('bacal_sim'))
    return share / 'scenarios' / f'{name}.yaml'


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='virtual_stand', description=__doc__.splitlines()[0])
    parser.add_argument('--scenario', default=DEFAULTS['scenario'],
                        help='scenario YAML path, or the name of a shipped one (default, short)')
    parser.add_argument('--speed', type=float, default=DEFAULTS['speed'],
                        help='simulated seconds per wall second (default 1)')
    parser.add_argument('--tty-dir', default=DEFAULTS['tty_dir'],
                        help='directory for the device symlinks turntable and accel')
    parser.add_argument('--truth-out', default=DEFAULTS['truth_out'],
                        help='write the truth (parameters, stand, injected errors) to this YAML')
    parser.add_argument('--params-out', default=DEFAULTS['params_out'],
                        help='write the estimator stand parameter file (known stand quantities, '
                             'plan) for this scenario to this YAML')
    parser.add_argument('--params-base', default=DEFAULTS['params_base'],
                        help='complete the written stand file from this one (its other '
                             'parameters; the scenario sets the stand quantities and plan)')
    parser.add_argument('--seed', type=int, default=DEFAULTS['seed'],
                        help='seed of every random draw')
    parser.add_argument('--clock-rate', type=float, default=DEFAULTS['clock_rate'],
                        help='/clock messages per wall second (default 100)')
    parser.add_argument('--epoch', type=float, default=DEFAULTS['epoch'],
                        help='/clock value at the start of the simulation, s (default 1.7e9)')
    return parser.parse_args(argv)


class VirtualStandNode(Node):
    """Thin ROS wrapper of the virtual stand."""

    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__('virtual_stand')
        values = declare(self, [replace(spec, default=getattr(args, spec.name))
                                for spec in PARAMETERS])
        self.speed: float = values['speed']
        self.tty_dir = Path(values['tty_dir'])
        self.truth_out: str = values['truth_out']
        self.params_out: str = values['params_out']
        self.params_base: str = values['params_base']
        self.seed: int = values['seed']
        self.clock_rate: float = values['clock_rate']
        self.epoch: float = values['epoch']
        self.scenario = load_scenario(scenario_path(values['scenario']))
        self.stand = VirtualStand(self.scenario, self.seed, self.tty_dir, self.speed)
        self.clock_pub = self.create_publisher(Clock, topics.CLOCK, 10)
        self.face_client = self.create_client(SetParameters,
                                              f'{topics.FACE_OWNER}/set_parameters')
        self.face_outbox: queue.Queue[int] = queue.Queue()
        self.face_call: Future | None = None
        self.face_waiting_since: float | None = None
        self.create_timer(FACE_POLL_S, self._send_face)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, DIAGNOSTICS)
        self.inbox: queue.Queue[tuple[str, float | str]] = queue.Queue()
        self.create_subscription(Float64, topics.NEXT_ANGLE, self._on_next_angle, LATCHED)
        self.create_subscription(UInt8, topics.FACE_REQUEST, self._on_face_request, LATCHED)
        if self.scenario.operator.display is not None or self.stand.triggered:
            self.create_subscription(String, topics.STATUS, self._on_status, LATCHED)
        self.faces_announced: list[int] = []
        self._lost_reported = 0
        self.stop_event = threading.Event()
        self.failure: BaseException | None = None
        self.lock = threading.Lock()
        self.thread = threading.Thread(target=self._run, name='virtual_stand_sim', daemon=True)

    def _on_next_angle(self, msg: Float64) -> None:
        self.inbox.put(('next_angle', msg.data))

    def _on_face_request(self, msg: UInt8) -> None:
        self.inbox.put(('face_request', float(msg.data)))

    def _on_status(self, msg: String) -> None:
        try:
            self.inbox.put(('state', RunStatus.parse(msg.data).state))
        except StatusError as exc:
            self.get_logger().warn(f'operator: unreadable {topics.STATUS}: {exc}',
                                   throttle_duration_sec=10.0)

    def _send_face(self) -> None:
        """Set the next announced face on the face node once the last one was accepted."""
        if self.face_call is not None:
            if not self.face_call.done():
                return
            result = self.face_call.result()
            if result is not None and not result.results[0].successful:
                self.get_logger().error(f'operator: {topics.FACE_OWNER} refused the face: '
                                        f'{result.results[0].reason}')
            self.face_call = None
        if self.face_outbox.empty():
            return
        if not self.face_client.service_is_ready():
            now = time.monotonic()
            if self.face_waiting_since is None:
                self.face_waiting_since = now
            elif now - self.face_waiting_since > FACE_WAIT_WARN_S:
                self.get_logger().warn(f'operator: waiting for {topics.FACE_OWNER} to tell it '
                                       'the face', throttle_duration_sec=FACE_WAIT_WARN_S)
            return
        self.face_waiting_since = None
        face = self.face_outbox.get_nowait()
        request = SetParameters.Request()
        request.parameters = [Parameter(name='face', value=ParameterValue(
            type=ParameterType.PARAMETER_INTEGER, integer_value=face))]
        self.face_call = self.face_client.call_async(request)

    def start(self) -> bool:
        """Open the ptys, write the truth and stand file, start simulating; False on failure."""
        try:
            self.stand.start()
            self._write_truth()
            if self.params_out:
                base = load_parameter_file(Path(self.params_base)) if self.params_base else None
                write_atomically(Path(self.params_out), self.stand.stand_parameter_file(base))
        except OSError as exc:
            print(f'virtual_stand: cannot set up the devices: {exc}', file=sys.stderr)
            return False
        except StandConfigError as exc:
            print(f'virtual_stand: --params-base {self.params_base}: {exc}', file=sys.stderr)
            return False
        self.sim_clock = SimClock(self.speed, time.monotonic(), self.epoch)
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(
            f'virtual stand "{self.scenario.name}" at {self.speed:g}x: '
            f'{self.tty_dir / "turntable"} ({self.scenario.table.kind} table), '
            f'{self.tty_dir / "accel"} ({self.scenario.accel.rate_hz:g} Hz), seed {self.seed}')
        self.thread.start()
        return True

    def exit_status(self) -> int:
        """Return 1 (with the line on stderr) when the simulation thread failed, else 0."""
        if self.failure is not None:
            print(f'virtual_stand: simulation failed: {self.failure}', file=sys.stderr)
            return 1
        return 0

    def _write_truth(self) -> None:
        if self.truth_out:
            write_atomically(Path(self.truth_out), self.stand.truth().to_yaml())

    @staticmethod
    def _stamp(seconds: float) -> Time:
        sec, nanosec = divmod(int(round(seconds * 1e9)), 1_000_000_000)
        return Time(sec=sec, nanosec=nanosec)

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # reported by the main thread, which then exits non-zero
            if self.context.ok() and not self.stop_event.is_set():
                self.failure = exc
                self.get_logger().fatal(f'simulation thread failed: {exc!r}')
        finally:
            self.stop_event.set()

    def _loop(self) -> None:
        period = 1.0 / self.clock_rate
        next_tick = time.monotonic()
        setups = 0
        while not self.stop_event.is_set():
            now = time.monotonic()
            if now >= next_tick:
                t = self.sim_clock.sim_time(now)
                with self.lock:
                    while not self.inbox.empty():
                        kind, value = self.inbox.get_nowait()
                        if isinstance(value, str):
                            self.stand.on_run_state(t, value)
                        elif kind == 'next_angle':
                            if not self.stand.on_next_angle(t, value) \
                                    and self.stand.operator.rejected_targets[-1:] == \
                                    [math.degrees(value)]:
                                self.get_logger().warn(
                                    f'operator: next angle {math.degrees(value):.3f} deg is '
                                    'beyond the table range of +-360 deg; not turning',
                                    throttle_duration_sec=10.0)
                        else:
                            self.stand.on_face_request(t, int(value))
                    faces = self.stand.advance(t)
                    stalls, self.stand.clock_stalls = self.stand.clock_stalls, []
                for face in faces:
                    self.face_outbox.put(face)
                    self.faces_announced.append(face)
                    self.get_logger().info(f'operator: face {face}'
                                           + (' (re-mounting)' if face == 0 else ' mounted'))
                self.clock_pub.publish(Clock(clock=self._stamp(self.epoch + t)))
                for wall_s in stalls:
                    self.get_logger().warn(f'clock_stall fault: the stand and /clock pause for '
                                           f'{wall_s:g} wall s at {t:.3f} s')
                    paused = time.monotonic()
                    self.stop_event.wait(wall_s)
                    self.sim_clock.wall_start += time.monotonic() - paused
                    next_tick = time.monotonic()
                if len(self.stand.setups) != setups:
                    setups = len(self.stand.setups)
                    self._write_truth()
                next_tick += period
                if next_tick < now:
                    next_tick = now + period
            port = self.stand.ports['turntable']
            timeout = max(0.0, next_tick - time.monotonic())
            if port.is_open:
                ready, _, _ = select.select([port.fileno()], [], [], timeout)
                if ready:
                    with self.lock:
                        self.stand.service_turntable(self.sim_clock.sim_time(time.monotonic()))
            else:
                time.sleep(timeout)

    def _publish_diagnostics(self) -> None:
        with self.lock:
            counters = self.stand.counters()
            t = self.stand.t
            face = self.stand.face
        level, message = diagnostics.OK, f'simulating at {self.speed:g}x'
        lost = counters['accel_bytes_dropped'] + counters['turntable_bytes_dropped']
        if lost:
            level, message = diagnostics.WARN, f'{lost} bytes dropped on full or closed ptys'
        if lost > self._lost_reported:
            self.get_logger().warn(
                f'{lost - self._lost_reported} more bytes dropped on full or closed ptys '
                f'({lost} in all): is a driver reading {self.tty_dir}?',
                throttle_duration_sec=10.0)
            self._lost_reported = lost
        self.diag_pub.publish(diagnostics.array(self, diagnostics.status(
            'virtual_stand', level, message, {'sim_time_s': f'{t:.3f}', 'face': face, **counters},
            hardware_id=f'bacal_sim/{self.scenario.name}')))

    def shutdown(self) -> None:
        """Stop the simulation thread, write the final truth and hang up the ptys."""
        self.stop_event.set()
        if self.thread.is_alive():
            self.thread.join(timeout=5.0)
        with self.lock:
            if self.stand.started:
                self._write_truth()
            self.stand.close()


def main(argv: list[str] | None = None) -> int:
    """Run the stand; status 2 for a bad scenario or parameter, 1 when the devices fail."""
    raw = sys.argv if argv is None else ['virtual_stand', *argv]
    args = parse_args(remove_ros_args(raw)[1:])
    return run_node('virtual_stand', lambda: VirtualStandNode(args), raw,
                    errors=(ScenarioError,), start=VirtualStandNode.start,
                    close=VirtualStandNode.shutdown, done=lambda node: node.stop_event.is_set(),
                    status=VirtualStandNode.exit_status)


if __name__ == '__main__':
    sys.exit(main())
