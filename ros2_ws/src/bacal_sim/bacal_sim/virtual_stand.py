r"""ROS 2 node ``virtual_stand``: the simulated stand on pseudo-terminals, its clock and operator.

The node runs :class:`bacal_sim.stand.VirtualStand` in a simulation thread paced by the wall
clock (simulated time = speed x wall time since the start), serves the turntable pty as soon as
the driver writes to it, writes accelerometer frames in batches, publishes ``/clock`` from
simulated time, and plays the operator: it reads ``/bacal/run/next_angle`` and
``/bacal/run/face_request`` and publishes ``/bacal/run/face``. Drivers open
``<tty_dir>/turntable`` and ``<tty_dir>/accel``. The node itself runs on the system clock.

    ros2 run bacal_sim virtual_stand --scenario short --speed 30 --tty-dir /tmp/stand \\
        --truth-out /tmp/stand/truth.yaml --params-out /tmp/stand/stand.yaml --seed 1
"""

import argparse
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
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, UInt8
import yaml

from bacal_ros import main as ros_main
from bacal_sim.scenario import load_scenario, ScenarioError
from bacal_sim.stand import SimClock, VirtualStand

LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)


def scenario_path(name: str) -> Path:
    """Return the scenario file for a path or the name of a shipped scenario (``short``)."""
    path = Path(name)
    if path.suffix in ('.yaml', '.yml') or os.sep in name:
        return path
    share = Path(get_package_share_directory('bacal_sim'))
    return share / 'scenarios' / f'{name}.yaml'


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='virtual_stand', description=__doc__.splitlines()[0])
    parser.add_argument('--scenario', default='default',
                        help='scenario YAML path, or the name of a shipped one (default, short)')
    parser.add_argument('--speed', type=float, default=1.0,
                        help='simulated seconds per wall second (default 1)')
    parser.add_argument('--tty-dir', default='/tmp/bacal-stand',
                        help='directory for the device symlinks turntable and accel')
    parser.add_argument('--truth-out', default='',
                        help='write the truth (parameters, stand, injected errors) to this YAML')
    parser.add_argument('--params-out', default='',
                        help='write the estimator stand parameter file (known stand quantities, '
                             'plan) for this scenario to this YAML')
    parser.add_argument('--seed', type=int, default=0, help='seed of every random draw')
    parser.add_argument('--clock-rate', type=float, default=100.0,
                        help='/clock messages per wall second (default 100)')
    parser.add_argument('--epoch', type=float, default=1.7e9,
                        help='/clock value at the start of the simulation, s (default 1.7e9)')
    return parser.parse_args(argv)


class VirtualStandNode(Node):
    """Thin ROS wrapper of the virtual stand."""

    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__('virtual_stand')
        self.scenario_name = self._param(
            'scenario', args.scenario, 'scenario YAML path or shipped scenario name')
        self.speed = self._param('speed', args.speed, 'simulated s per wall s (dimensionless)',
                                 floating=(1e-3, 1000.0))
        self.tty_dir = Path(self._param('tty_dir', args.tty_dir,
                                        'directory of the device symlinks turntable, accel'))
        self.truth_out = self._param('truth_out', args.truth_out,
                                     'truth YAML file to write (empty: none)')
        self.params_out = self._param('params_out', args.params_out,
                                      'estimator stand parameter file to write (empty: none)')
        self.seed = self._param('seed', args.seed, 'seed of every random draw',
                                integer=(0, 2 ** 31 - 1))
        self.clock_rate = self._param('clock_rate', args.clock_rate,
                                      '/clock publications per wall second, Hz',
                                      floating=(1.0, 1000.0))
        self.epoch = self._param('epoch', args.epoch, '/clock value at the start, s',
                                 floating=(0.0, 4.0e9))
        self.scenario = load_scenario(scenario_path(self.scenario_name))
        self.stand = VirtualStand(self.scenario, self.seed, self.tty_dir)
        self.clock_pub = self.create_publisher(Clock, '/clock', 10)
        self.face_pub = self.create_publisher(UInt8, '/bacal/run/face', LATCHED)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.inbox: queue.Queue[tuple[str, float]] = queue.Queue()
        self.create_subscription(Float64, '/bacal/run/next_angle',
                                 lambda m: self.inbox.put(('next_angle', m.data)), LATCHED)
        self.create_subscription(UInt8, '/bacal/run/face_request',
                                 lambda m: self.inbox.put(('face_request', float(m.data))),
                                 LATCHED)
        self.create_timer(1.0, self._publish_diagnostics)
        self.faces_announced: list[int] = []
        self._lost_reported = 0
        self.stop_event = threading.Event()
        self.failure: BaseException | None = None
        self.lock = threading.Lock()
        self.stand.start()
        self._write_truth()
        if self.params_out:
            self._write(Path(self.params_out), yaml.safe_dump(
                {'bacal_estimator': {'ros__parameters': self.stand.stand_parameters()}},
                sort_keys=False))
        self.sim_clock = SimClock(self.speed, time.monotonic(), self.epoch)
        self.thread = threading.Thread(target=self._run, name='virtual_stand_sim', daemon=True)
        self.get_logger().info(
            f'virtual stand "{self.scenario.name}" at {self.speed:g}x: '
            f'{self.tty_dir / "turntable"} ({self.scenario.table.kind} table), '
            f'{self.tty_dir / "accel"} ({self.scenario.accel.rate_hz:g} Hz), seed {self.seed}')
        self.thread.start()

    def _param(self, name, default, description, floating=None, integer=None):
        descriptor = ParameterDescriptor(description=description, read_only=True)
        if floating is not None:
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(floating[0]), to_value=float(floating[1]), step=0.0)]
        if integer is not None:
            descriptor.integer_range = [IntegerRange(from_value=integer[0], to_value=integer[1],
                                                     step=1)]
        return self.declare_parameter(name, default, descriptor).value

    @staticmethod
    def _write(path: Path, text: str) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f'.{path.name}.tmp')
        tmp.write_text(text)
        os.replace(tmp, path)

    def _write_truth(self) -> None:
        if self.truth_out:
            self._write(Path(self.truth_out),
                        yaml.safe_dump(self.stand.truth_document(), sort_keys=False))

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
                        if kind == 'next_angle':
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
                for face in faces:
                    self.face_pub.publish(UInt8(data=face))
                    self.faces_announced.append(face)
                    self.get_logger().info(f'operator: face {face}'
                                           + (' (re-mounting)' if face == 0 else ' mounted'))
                self.clock_pub.publish(Clock(clock=self._stamp(self.epoch + t)))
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
        status = DiagnosticStatus(level=DiagnosticStatus.OK, name='virtual_stand',
                                  hardware_id=f'bacal_sim/{self.scenario.name}',
                                  message=f'simulating at {self.speed:g}x')
        lost = counters['accel_bytes_dropped'] + counters['turntable_bytes_dropped']
        if lost:
            status.level = DiagnosticStatus.WARN
            status.message = f'{lost} bytes dropped on full or closed ptys'
        if lost > self._lost_reported:
            self.get_logger().warn(
                f'{lost - self._lost_reported} more bytes dropped on full or closed ptys '
                f'({lost} in all): is a driver reading {self.tty_dir}?',
                throttle_duration_sec=10.0)
            self._lost_reported = lost
        values = {'sim_time_s': f'{t:.3f}', 'face': str(face)}
        values.update({k: str(v) for k, v in counters.items()})
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)

    def shutdown(self) -> None:
        """Stop the simulation thread, write the final truth and hang up the ptys."""
        self.stop_event.set()
        self.thread.join(timeout=5.0)
        with self.lock:
            self._write_truth()
            self.stand.close()


def main(argv: list[str] | None = None) -> int:
    raw = sys.argv if argv is None else ['virtual_stand', *argv]
    stop = ros_main.init(raw)
    args = parse_args(rclpy.utilities.remove_ros_args(raw)[1:])
    node = None
    try:
        node = VirtualStandNode(args)
        ros_main.spin_until_stopped(node, stop, done=node.stop_event.is_set)
        if node.failure is not None:
            print(f'virtual_stand: simulation failed: {node.failure}', file=sys.stderr)
            return 1
        return 0
    except ScenarioError as exc:
        print(f'virtual_stand: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:
        print(f'virtual_stand: cannot set up the devices: {exc}', file=sys.stderr)
        return 1
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        if node is not None:
            node.shutdown()
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
