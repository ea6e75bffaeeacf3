"""Estimator node: finds the dwells of a run, follows the plan and estimates the calibration.

``ros2 run bacal_estimator estimator --ros-args --params-file stand.yaml`` subscribes to the
contract topics (``/bacal/turntable/angle``, ``/bacal/accel/specific_force``, ``/bacal/run/face``),
feeds them to the pure run logic (``bacal_core.run.logic``, the same code replay uses),
publishes the run status and progress (DESIGN.md 5), and, when both faces are complete or on
``~/estimate``, runs the method and publishes the calibration file on ``/bacal/estimator/result``
(and writes ``<output_dir>/calibration.yaml``).

Everything the logic decides on that is not in a stamped message is published on
``/bacal/estimator/run_inputs`` (YAML, transient-local): the time each face change took effect,
the stamp of the first table and accelerometer message the node received (a recorder started
earlier holds more), the parameters in effect (``level_arcsec`` may be set during the run) and
which dwells each estimate used, so a replay of the recording reproduces the live result bit for
bit.
"""

import array
import math
import os
from pathlib import Path
import sys
import tempfile
from typing import Any, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
import rclpy
from rclpy.exceptions import ParameterException, ParameterUninitializedException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64, String, UInt8
from std_srvs.srv import Trigger
import yaml

from bacal_core.pipeline import calibrate
from bacal_core.run.config import PARAMETERS, SPECS, StandConfig, StandConfigError
from bacal_core.run.logic import (ACCEL_TOPIC, ANGLE_TOPIC, DwellClosed, FACE_TOPIC, FaceChanged,
                                  InputRejected, PlanComplete, RUN_INPUTS_TOPIC, RunLogic,
                                  stamp_to_ns)
from bacal_ros import main as ros_main

RESULT_TOPIC = '/bacal/estimator/result'
STATUS_TOPIC = '/bacal/run/status'
NEXT_ANGLE_TOPIC = '/bacal/run/next_angle'
FACE_REQUEST_TOPIC = '/bacal/run/face_request'
DWELLS_TOPIC = '/bacal/estimator/dwells'
TARGET_TOPIC = '/bacal/turntable/target'

LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)
HISTORY = QoSProfile(depth=1000, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)
# Reliable and deep: a message lost here but recorded would make live and replay differ.
DATA_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)

ROS_TYPES = {'double': ParameterType.PARAMETER_DOUBLE,
             'integer': ParameterType.PARAMETER_INTEGER,
             'bool': ParameterType.PARAMETER_BOOL,
             'string': ParameterType.PARAMETER_STRING,
             'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY}
UNSET_TYPES = {'double': Parameter.Type.DOUBLE, 'integer': Parameter.Type.INTEGER,
               'bool': Parameter.Type.BOOL, 'string': Parameter.Type.STRING,
               'double_array': Parameter.Type.DOUBLE_ARRAY}


def descriptor(spec: Any) -> ParameterDescriptor:
    """Return the ROS parameter descriptor of a `stand_config.ParameterSpec`."""
    constraints = []
    if spec.unit:
        constraints.append(f'unit: {spec.unit}')
    if spec.choices:
        constraints.append(f'one of: {", ".join(spec.choices)}')
    if spec.length:
        constraints.append(f'{spec.length} values')
    if spec.low is not None and spec.kind == 'double_array':
        constraints.append(f'each in [{spec.low:g}, {spec.high:g}]')
    desc = ParameterDescriptor(type=ROS_TYPES[spec.kind], description=spec.description,
                               additional_constraints='; '.join(constraints),
                               read_only=spec.read_only)
    if spec.kind == 'double' and spec.low is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=float(spec.low),
                                                        to_value=float(spec.high), step=0.0)]
    if spec.kind == 'integer' and spec.low is not None:
        desc.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high),
                                           step=1)]
    return desc


def ros_value(value: Any) -> Any:
    """Return a ROS parameter value with arrays (``array('d')``) as lists."""
    if isinstance(value, (array.array, tuple)):
        return list(value)
    return value


def plain(value: Any) -> Any:
    """Return ``value`` with numpy scalars and tuples turned into YAML-safe types."""
    if isinstance(value, dict):
        return {str(k) if not isinstance(k, int) else k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if hasattr(value, 'item'):
        return value.item()
    return value


def write_atomically(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file, so no reader sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', dir=path.parent)
    try:
        os.fchmod(fd, 0o644)
        with os.fdopen(fd, 'w') as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class EstimatorNode(Node):
    """Thin ROS shell around `RunLogic` and `calibration.calibrate`."""

    def __init__(self) -> None:
        super().__init__('bacal_estimator')
        for spec in PARAMETERS:
            initial = UNSET_TYPES[spec.kind] if spec.default is None else spec.default
            self.declare_parameter(spec.name, initial, descriptor(spec))
        given = {spec.name: self._value(spec.name) for spec in PARAMETERS}
        self.config = StandConfig.from_values(given)
        self.logic = RunLogic(self.config.run_settings(), self.config.plan())
        self.estimates = 0
        self.last_error = ''
        self.level_history: list[dict[str, Any]] = []
        self._last_published: dict[str, Any] = {}
        self._first_seen: set[str] = set()

        self.status_pub = self.create_publisher(String, STATUS_TOPIC, LATCHED)
        self.next_pub = self.create_publisher(Float64, NEXT_ANGLE_TOPIC, LATCHED)
        self.face_req_pub = self.create_publisher(UInt8, FACE_REQUEST_TOPIC, LATCHED)
        self.dwells_pub = self.create_publisher(String, DWELLS_TOPIC,
                                                QoSProfile(depth=100,
                                                           reliability=ReliabilityPolicy.RELIABLE))
        self.result_pub = self.create_publisher(String, RESULT_TOPIC, LATCHED)
        self.inputs_pub = self.create_publisher(String, RUN_INPUTS_TOPIC, HISTORY)
        self.target_pub = self.create_publisher(Float64, TARGET_TOPIC,
                                                QoSProfile(depth=1,
                                                           reliability=ReliabilityPolicy.RELIABLE))
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)

        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_subscription(JointState, ANGLE_TOPIC, self._on_angle, DATA_QOS)
        self.create_subscription(Imu, ACCEL_TOPIC, self._on_accel, DATA_QOS)
        self.create_subscription(UInt8, FACE_TOPIC, self._on_face, LATCHED)
        self.create_service(Trigger, '~/estimate', self._srv_estimate)
        self.create_service(Trigger, '~/reset', self._srv_reset)
        self.create_timer(self.config['status_period_s'], self._on_timer)

        self._publish_inputs({'kind': 'parameters', 'stamp_ns': self._now_ns(),
                              'parameters': plain(dict(self.config.values))})
        self._publish_progress(force=True)
        out = self.config['output_dir'] or '(none: result topic only)'
        self.get_logger().info(
            f'estimator ready: plan {self.config["plan"]} ({len(self.logic.plan.positions)} '
            f'positions), settle {self.config["settle_s"]:g} s, dwell {self.config["dwell_s"]:g}'
            f' s, output_dir {out}')

    def _value(self, name: str) -> Any:
        try:
            return ros_value(self.get_parameter(name).value)
        except ParameterUninitializedException:
            return None

    # ------------------------------------------------------------------ inputs

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _first(self, stream: str, msg: Any) -> None:
        if stream in self._first_seen:
            return
        self._first_seen.add(stream)
        self._publish_inputs({'kind': 'first_data', 'stream': stream,
                              'stamp_ns': stamp_to_ns(msg.header.stamp)})

    def _on_angle(self, msg: JointState) -> None:
        self._first('angle', msg)
        self._handle(self.logic.add_joint_state(msg))

    def _on_accel(self, msg: Imu) -> None:
        self._first('accel', msg)
        self._handle(self.logic.add_imu(msg))

    def _on_face(self, msg: UInt8) -> None:
        stamp = self._now_ns()
        if self.logic.processed_ns is not None and stamp < self.logic.processed_ns:
            stamp = self.logic.processed_ns
        self._publish_inputs({'kind': 'face', 'stamp_ns': stamp, 'face': int(msg.data)})
        self.get_logger().info(f'face {msg.data} received (takes effect at '
                               f'{stamp / 1e9:.3f} s)')
        self._handle(self.logic.add_face(stamp, int(msg.data)))

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        overrides = {}
        for p in params:
            if p.name not in SPECS:
                continue
            overrides[p.name] = ros_value(p.value)
        try:
            config = self.config.with_overrides(overrides)
        except StandConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.config = config
        stamp = self._now_ns()
        if 'level_arcsec' in overrides:
            entry = {'stamp_ns': stamp, 'level_arcsec': list(config['level_arcsec'])}
            self.level_history.append(entry)
            self.get_logger().info(f'level_arcsec set to {config["level_arcsec"]} at '
                                   f'{stamp / 1e9:.3f} s')
        self._publish_inputs({'kind': 'parameters', 'stamp_ns': stamp,
                              'parameters': plain(dict(config.values))})
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ events

    def _handle(self, events: list) -> None:
        if not events:
            return
        for event in events:
            if isinstance(event, DwellClosed):
                rec = event.record
                self.dwells_pub.publish(String(data=yaml.safe_dump(plain(rec.to_dict()),
                                                                   sort_keys=False)))
                if rec.accepted:
                    self.get_logger().info(
                        f'dwell {rec.index} accepted: face {rec.face}, phi '
                        f'{math.degrees(rec.phi):.4f} deg, {rec.n_windows} windows')
                else:
                    self.get_logger().warning(f'dwell {rec.index} rejected: {rec.reason}')
            elif isinstance(event, FaceChanged):
                self.get_logger().info(f'face {event.face} in effect from {event.t:.3f} s')
            elif isinstance(event, InputRejected):
                self.get_logger().warning(f'{event.stream} input rejected: {event.reason}',
                                          throttle_duration_sec=5.0)
            elif isinstance(event, PlanComplete):
                self.get_logger().info(f'plan complete with {event.n_dwells} dwells')
                if self.config['estimate_on_complete']:
                    self._estimate('plan complete')
        self._publish_progress()

    def _estimate(self, why: str) -> tuple[bool, str]:
        records = self.logic.accepted
        stamp = self._now_ns()
        used = [r.index for r in records]
        self._publish_inputs({'kind': 'estimate', 'stamp_ns': stamp, 'reason': why,
                              'dwells': used})
        provenance = {'source': 'live', 'node': self.get_fully_qualified_name(),
                      'reason': why, 'dwells_used': len(used),
                      'dwells_rejected': len(self.logic.records) - len(used),
                      'level_arcsec': list(self.config['level_arcsec']),
                      'level_history': self.level_history,
                      'plan': self.config['plan'],
                      'noise_floor_ug': self.config['noise_floor_ug']}
        try:
            run = self.logic.run_data(self.config.stand(), {'plan': self.config['plan']})
            result = calibrate(run, self.config.options(), self.config.priors(), provenance)
            text = result.to_yaml()
        except ValueError as exc:
            self.last_error = f'estimate failed ({why}): {exc}'
            self.get_logger().error(self.last_error)
            self._publish_progress(force=True)
            return False, self.last_error
        self.estimates += 1
        self.last_error = ''
        self.result_pub.publish(String(data=text))
        message = f'estimated from {len(used)} dwells ({why})'
        if self.config['output_dir']:
            path = Path(self.config['output_dir']) / 'calibration.yaml'
            try:
                write_atomically(path, text)
            except OSError as exc:
                self.last_error = f'cannot write {path}: {exc}'
                self.get_logger().error(self.last_error)
                return False, f'{message}, but {self.last_error}'
            message += f'; written to {path}'
        self.get_logger().info(message)
        self._publish_progress(force=True)
        return True, message

    # ------------------------------------------------------------------ services

    def _srv_estimate(self, request: Trigger.Request, response: Trigger.Response
                      ) -> Trigger.Response:
        response.success, response.message = self._estimate('requested')
        return response

    def _srv_reset(self, request: Trigger.Request, response: Trigger.Response
                   ) -> Trigger.Response:
        n = len(self.logic.records)
        self.logic.reset()
        self._publish_inputs({'kind': 'reset', 'stamp_ns': self._now_ns()})
        self._publish_progress(force=True)
        response.success = True
        response.message = f'run reset: {n} dwell record(s) forgotten'
        self.get_logger().info(response.message)
        return response

    # ------------------------------------------------------------------ outputs

    def _publish_inputs(self, entry: dict[str, Any]) -> None:
        self.inputs_pub.publish(String(data=yaml.safe_dump(entry, sort_keys=False)))

    def _status(self) -> dict[str, Any]:
        status = self.logic.status()
        status['estimates'] = self.estimates
        status['level_arcsec'] = list(self.config['level_arcsec'])
        if self.last_error:
            status['error'] = self.last_error
        return status

    def _publish_progress(self, force: bool = False) -> None:
        status = self._status()
        nxt = self.logic.next_angle()
        request = int(status['face_request'])
        key = {'state': status['state'], 'done': status['positions_done'],
               'face': status['face'], 'error': self.last_error, 'estimates': self.estimates}
        if force or key != self._last_published.get('status'):
            self.status_pub.publish(String(data=yaml.safe_dump(plain(status), sort_keys=False)))
            self._last_published['status'] = key
        next_key = 'nan' if math.isnan(nxt) else nxt
        if force or next_key != self._last_published.get('next'):
            self.next_pub.publish(Float64(data=nxt))
            if self.config['drive_table'] and not math.isnan(nxt) and \
                    next_key != self._last_published.get('next'):
                self.target_pub.publish(Float64(data=nxt))
                self.get_logger().info(f'table target {math.degrees(nxt):.4f} deg')
            self._last_published['next'] = next_key
        if force or request != self._last_published.get('request'):
            self.face_req_pub.publish(UInt8(data=request))
            self._last_published['request'] = request

    def _on_timer(self) -> None:
        status = self._status()
        self.status_pub.publish(String(data=yaml.safe_dump(plain(status), sort_keys=False)))
        diag = DiagnosticArray()
        diag.header.stamp = self.get_clock().now().to_msg()
        level = DiagnosticStatus.OK
        message = status['state']
        if self.last_error:
            level, message = DiagnosticStatus.ERROR, self.last_error
        elif status['state'] == 'waiting_for_data':
            level = DiagnosticStatus.WARN
        values = [KeyValue(key=k, value=str(status[k])) for k in
                  ('state', 'face', 'positions_done', 'positions_total', 'dwells_accepted',
                   'dwells_rejected', 'estimates')]
        values += [KeyValue(key=k, value=str(v)) for k, v in status['warnings'].items()]
        diag.status = [DiagnosticStatus(level=level, name='bacal_estimator: run',
                                        hardware_id='bacal_estimator', message=message,
                                        values=values)]
        self.diag_pub.publish(diag)


def main(args: Optional[list[str]] = None) -> int:
    stop = ros_main.init(args)
    node: Optional[EstimatorNode] = None
    try:
        node = EstimatorNode()
        ros_main.spin_until_stopped(node, stop)
        node.get_logger().info(f'{stop.name} received: stopping')
        return 0
    except (StandConfigError, ParameterException) as exc:
        print(f'estimator: {exc}', file=sys.stderr)
        return 1
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
