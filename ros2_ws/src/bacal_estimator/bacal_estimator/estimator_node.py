"""Estimator node: finds the dwells of a run, follows the plan and estimates the calibration.

``ros2 run bacal_estimator estimator --ros-args --params-file stand.yaml`` subscribes to the
contract topics (``/bacal/turntable/angle``, ``/bacal/accel/specific_force``, ``/bacal/run/face``),
feeds them to the pure run logic (``bacal_core.run.logic``, the same code replay uses; a window
whose ``header.frame_id`` is not the ``frame_id`` parameter is a rejected input),
publishes the run status and progress (DESIGN.md 5), and, when both faces are complete or on
``~/estimate``, runs the method and publishes the calibration file on ``/bacal/estimator/result``
(and writes ``<output_dir>/calibration.yaml``).

Beside the YAML status it publishes plottable monitoring (``bacal_core.run.monitoring``, as
``sensor_msgs/JointState``): the progress, each accepted dwell's mean and σ, and after each
estimate its χ², residuals and parameters with their σ. Interim estimates, as soon as the
accepted dwells determine one (five distinct angles on each face), run on a worker thread
(`InterimWorker`) so they never hold up the data callbacks; they publish only monitoring, record
no run input and leave the final calibration as it would be without them.

Everything the logic decides on that is not in a stamped message is published on
``/bacal/estimator/run_inputs`` (YAML, transient-local): the time each face change took effect,
the stamp of the first table and accelerometer message the node received (a recorder started
earlier holds more), the parameters in effect (``level_arcsec`` may be set during the run) and
which dwells each estimate used, so a replay of the recording reproduces the live result bit for
bit.

Each closed dwell and each ``level_arcsec`` set is also written to the run journal,
``<output_dir>/run_journal.yaml`` (`bacal_core.run.journal`, atomic). Started with ``resume:
true`` (the supervisor restarts a dead estimator so), the node takes the journal's dwell records
and level history back, publishes them again on ``/bacal/estimator/dwells`` (a transient-local
history, like the run inputs, so a recorder that restarts later still receives every record),
publishes a ``resume`` run input naming them and goes on with the next position: no accepted
dwell is lost, only the one in progress when it died. A journal written
under other run settings or another plan is refused and the node exits with status 2.

On sim time (``use_sim_time: true``) a timer on the steady clock watches ``/clock``
(`bacal_core.run.clockwatch`): when it has not advanced for ``clock_stall_s`` wall seconds the
node logs a warning (again every 5 s), publishes a WARN ``bacal_estimator: clock`` status on
``/diagnostics`` and ``clock_stalled_s`` in the run status, and clears both when it resumes.
"""

from dataclasses import dataclass, replace
import math
from pathlib import Path
import sys
import threading
import time
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.time import Time
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64, String, UInt8
from std_srvs.srv import Trigger

from bacal_core.files.yamlio import write_atomically
from bacal_core.pipeline import CalibrationResult
from bacal_core.run import monitoring, topics
from bacal_core.run.clockwatch import ClockWatch
from bacal_core.run.config import (group_names, PARAMETERS, SPECS, StandConfig,
                                   StandConfigError)
from bacal_core.run.inputs import add_imu, add_joint_state, stamp_to_ns
from bacal_core.run.journal import (Journal, JOURNAL_FILE, journal_settings, JournalError,
                                    read_journal, write_journal)
from bacal_core.run.logic import DwellClosed, FaceChanged, InputRejected, PlanComplete, RunLogic
from bacal_core.run.records import DwellRecord, RunInput
from bacal_core.run.session import calibrate_run, not_accepted_line
from bacal_core.run.status import RunStatus
from bacal_core.spec import ParameterSpec
from bacal_ros import diagnostics
from bacal_ros.main import run_node
from bacal_ros.params import declare, ros_value
from bacal_ros.qos import COMMAND, DATA, DIAGNOSTICS, HISTORY, LATCHED


#: The node's own parameter beside the stand parameters (`bacal_core.run.config.PARAMETERS`).
RESUME = ParameterSpec('resume', 'bool', False, 'take the dwell records and level history of '
                       'this run back from <output_dir>/run_journal.yaml (set when the '
                       'supervisor restarts the estimator)')

#: The estimate series of `monitoring.estimate_series` and the topics they go to.
ESTIMATE_TOPICS = {'fit': topics.FIT, 'parameters': topics.ESTIMATE_PARAMETERS,
                   'residuals_x': topics.RESIDUALS_X, 'residuals_y': topics.RESIDUALS_Y,
                   'residuals_z': topics.RESIDUALS_Z}


def joint_state(series: monitoring.Series) -> JointState:
    """Return a monitoring series as its message: names, values (position) and σ (effort)."""
    msg = JointState(name=list(series.names), position=list(series.values),
                     effort=list(series.sigmas))
    msg.header.stamp = Time(nanoseconds=series.stamp_ns).to_msg()
    msg.header.frame_id = series.frame_id
    return msg


@dataclass(frozen=True)
class Interim:
    """A finished interim estimate: its request number, result (None on failure) and cost."""

    seq: int
    result: CalibrationResult | None
    error: str
    seconds: float


class InterimWorker:
    """One thread that makes the newest requested interim estimate, off the executor thread.

    `submit` replaces a request still waiting (only the newest dwells matter, so a slow
    estimate is skipped over rather than queued), ``done`` is called on the worker thread after
    each estimate (the node triggers a guard condition with it) and `take` hands the finished
    ones to the executor thread.
    """

    def __init__(self, done: Callable[[], None]) -> None:
        self._done = done
        self._cond = threading.Condition()
        self._request: tuple[int, Callable[[], CalibrationResult]] | None = None
        self._finished: list[Interim] = []
        self._stopped = False
        self._thread = threading.Thread(target=self._loop, name='interim-estimates',
                                        daemon=True)
        self._thread.start()

    def submit(self, seq: int, job: Callable[[], CalibrationResult]) -> None:
        """Ask for estimate ``seq``, made by ``job()``, in place of any still waiting."""
        with self._cond:
            self._request = (seq, job)
            self._cond.notify()

    def cancel(self) -> None:
        """Forget the request still waiting."""
        with self._cond:
            self._request = None

    def take(self) -> list[Interim]:
        """Return the estimates finished since the last call, in the order they finished."""
        with self._cond:
            finished, self._finished = self._finished, []
        return finished

    def stop(self) -> None:
        """End the thread after the estimate in progress, if any."""
        with self._cond:
            self._stopped = True
            self._request = None
            self._cond.notify()
        self._thread.join(timeout=10.0)

    def _loop(self) -> None:
        while True:
            with self._cond:
                while self._request is None and not self._stopped:
                    self._cond.wait()
                request, self._request = self._request, None
                if self._stopped or request is None:
                    return
            seq, job = request
            start = time.monotonic()
            result: CalibrationResult | None = None
            try:
                result, error = job(), ''
            except Exception as exc:  # any failure is reported and the thread goes on
                error = f'{type(exc).__name__}: {exc}'
            with self._cond:
                self._finished.append(Interim(seq, result, error, time.monotonic() - start))
            self._done()


class EstimatorNode(Node):
    """Thin ROS shell around `RunLogic` and `run.session.calibrate_run`."""

    def __init__(self) -> None:
        super().__init__('bacal_estimator')
        self.config = StandConfig.from_values(declare(self, PARAMETERS, check=False))
        resume = bool(declare(self, (RESUME,))['resume'])
        self.logic = RunLogic(self.config.run_settings(), self.config.plan())
        self.journal_path = (Path(self.config['output_dir']) / JOURNAL_FILE
                             if self.config['output_dir'] else None)
        self.journal_error = ''
        self.estimates = 0
        self.last_error = ''
        self.level_history: list[dict[str, Any]] = []
        self._last_published: dict[str, Any] = {}
        self._first_seen: set[str] = set()
        self._requested = 0      # estimates asked for, interim and final, in order
        self._shown = 0          # the newest of them whose monitoring is published
        self.interims = 0

        self.status_pub = self.create_publisher(String, topics.STATUS, LATCHED)
        self.next_pub = self.create_publisher(Float64, topics.NEXT_ANGLE, LATCHED)
        self.face_req_pub = self.create_publisher(UInt8, topics.FACE_REQUEST, LATCHED)
        self.dwells_pub = self.create_publisher(String, topics.DWELLS, HISTORY)
        self.result_pub = self.create_publisher(String, topics.RESULT, LATCHED)
        self.inputs_pub = self.create_publisher(String, topics.RUN_INPUTS, HISTORY)
        self.target_pub = self.create_publisher(Float64, topics.TARGET, COMMAND)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, DIAGNOSTICS)
        self.progress_pub = self.create_publisher(JointState, topics.PROGRESS, LATCHED)
        self.dwell_stats_pub = self.create_publisher(JointState, topics.DWELL_STATS, HISTORY)
        self.estimate_pubs = {key: self.create_publisher(JointState, topic, HISTORY)
                              for key, topic in ESTIMATE_TOPICS.items()}
        self._interim_done = self.create_guard_condition(self._on_interim_done)
        self.worker = InterimWorker(self._interim_done.trigger)

        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_subscription(JointState, topics.ANGLE, self._on_angle, DATA)
        self.create_subscription(Imu, topics.SPECIFIC_FORCE, self._on_accel, DATA)
        self.create_subscription(UInt8, topics.FACE, self._on_face, LATCHED)
        self.create_service(Trigger, '~/estimate', self._srv_estimate)
        self.create_service(Trigger, '~/reset', self._srv_reset)
        self.create_timer(self.config['status_period_s'], self._on_timer)
        # On sim time this node's timers stop with /clock: a stall is judged on a steady one.
        self.clock_watch: ClockWatch | None = None
        if self.get_parameter('use_sim_time').value:
            self.clock_watch = ClockWatch(self.config['clock_stall_s'])
            self.create_timer(min(1.0, self.config['clock_stall_s'] / 4.0), self._on_clock_watch,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))

        self._publish_inputs(RunInput('parameters', self._now_ns(),
                                      parameters=dict(self.config.values)))
        resumed = self._resume() if resume else None
        self._publish_progress(force=True)
        out = self.config['output_dir'] or '(none: result topic only)'
        self.get_logger().info(
            f'estimator ready: plan {self.config["plan"]} ({len(self.logic.plan.positions)} '
            f'positions), settle {self.config["settle_s"]:g} s, dwell {self.config["dwell_s"]:g}'
            f' s, block frame {self.config["frame_id"]!r}, output_dir {out}')
        if resumed is not None and resumed.accepted and self.logic.progress.complete:
            self._estimate('plan complete (resumed)')

    # ------------------------------------------------------------------ journal

    def _journal_settings(self) -> dict[str, Any]:
        return journal_settings(self.config.values, group_names('run'))

    def _resume(self) -> Journal | None:
        """Take the journal's records back; JournalError (status 2) for a foreign journal."""
        if self.journal_path is None or not self.journal_path.is_file():
            where = self.journal_path or 'no output_dir'
            self.get_logger().warning(f'resume: no run journal ({where}); starting the run '
                                      'afresh')
            return None
        try:
            journal = read_journal(self.journal_path, self._journal_settings())
        except JournalError as exc:
            raise JournalError(f'resume: {exc}') from None
        self.logic.restore(journal.records)
        self.level_history = list(journal.level_history)
        for record in journal.records:
            self.dwells_pub.publish(String(data=record.to_yaml()))
        self._publish_inputs(RunInput('resume', self._now_ns(),
                                      dwells=tuple(r.index for r in journal.records)))
        done = sum(self.logic.progress.done)
        self.get_logger().warning(
            f'resumed from {self.journal_path}: {len(journal.records)} dwell records '
            f'({len(journal.accepted)} accepted), {done} of {len(self.logic.plan.positions)} '
            'positions done')
        return journal

    def _write_journal(self) -> None:
        if self.journal_path is None:
            return
        journal = Journal(self._journal_settings(), list(self.logic.records),
                          list(self.level_history))
        try:
            write_journal(self.journal_path, journal)
        except OSError as exc:
            error = f'cannot write the run journal {self.journal_path}: {exc}'
            if error != self.journal_error:
                self.get_logger().error(f'{error}; a restart would lose the dwells since')
            self.journal_error = error
            return
        self.journal_error = ''

    # ------------------------------------------------------------------ inputs

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _first(self, stream: str, msg: Any) -> None:
        if stream in self._first_seen:
            return
        self._first_seen.add(stream)
        self._publish_inputs(RunInput('first_data', stamp_to_ns(msg.header.stamp),
                                      stream=stream))

    def _on_angle(self, msg: JointState) -> None:
        self._first('angle', msg)
        self._handle(add_joint_state(self.logic, msg))

    def _on_accel(self, msg: Imu) -> None:
        self._first('accel', msg)
        self._handle(add_imu(self.logic, msg, self.config['frame_id']))

    def _on_face(self, msg: UInt8) -> None:
        stamp = self._now_ns()
        if self.logic.processed_ns is not None and stamp < self.logic.processed_ns:
            stamp = self.logic.processed_ns
        self._publish_inputs(RunInput('face', stamp, face=int(msg.data)))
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
        if self.clock_watch is not None:
            self.clock_watch.threshold_s = config['clock_stall_s']
        stamp = self._now_ns()
        if 'level_arcsec' in overrides:
            entry = {'stamp_ns': stamp, 'level_arcsec': list(config['level_arcsec'])}
            self.level_history.append(entry)
            self.get_logger().info(f'level_arcsec set to {config["level_arcsec"]} at '
                                   f'{stamp / 1e9:.3f} s')
            self._write_journal()
        self._publish_inputs(RunInput('parameters', stamp, parameters=dict(config.values)))
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ events

    def _handle(self, events: list) -> None:
        if not events:
            return
        interim = False
        if any(isinstance(event, DwellClosed) for event in events):
            self._write_journal()
        for event in events:
            if isinstance(event, DwellClosed):
                rec = event.record
                self.dwells_pub.publish(String(data=rec.to_yaml()))
                if rec.accepted:
                    self._publish_dwell_stats(rec)
                    interim = True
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
                    interim = not self._estimate('plan complete')[0]
        if interim:
            self._request_interim()
        self._publish_progress()

    def _request_interim(self) -> None:
        selected = tuple(self.logic.accepted)
        if not monitoring.interim_due(selected):
            return
        self._requested += 1
        config = self.config
        self.worker.submit(self._requested,
                           lambda: monitoring.interim_estimate(config, selected))

    def _on_interim_done(self) -> None:
        for done in self.worker.take():
            if done.result is None:
                self.get_logger().warning(f'interim estimate failed: {done.error}')
            elif done.seq > self._shown:
                self.interims += 1
                self._publish_estimate(done.seq, done.result, False, done.seconds)
                d = done.result.diagnostics
                self.get_logger().info(
                    f'interim estimate {self.interims} from {len(done.result.run.dwells)} '
                    f'dwells: chi2 {d.chi2:.1f} for {d.dof} dof, {done.seconds:.2f} s')

    def _estimate(self, why: str) -> tuple[bool, str]:
        selected = self.logic.accepted
        used = [r.index for r in selected]
        self._publish_inputs(RunInput('estimate', self._now_ns(), reason=why,
                                      dwells=tuple(used)))
        source = {'source': 'live', 'node': self.get_fully_qualified_name(), 'reason': why}
        start = time.monotonic()
        try:
            calibrated = calibrate_run(self.config, self.logic.records, selected, source,
                                       level_history=self.level_history)
        except ValueError as exc:
            self.last_error = f'estimate failed ({why}): {exc}'
            self.get_logger().error(self.last_error)
            self._publish_progress(force=True)
            return False, self.last_error
        text = calibrated.text
        self.estimates += 1
        self.last_error = ''
        self.result_pub.publish(String(data=text))
        self.worker.cancel()
        self._requested += 1
        self._publish_estimate(self._requested, calibrated.result, True,
                               time.monotonic() - start)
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
        verdict = calibrated.result.verdict
        if verdict.passed:
            self.get_logger().info(f'{message}; accepted')
        else:
            message += f'; {not_accepted_line(verdict.reasons)}'
            self.get_logger().warning(message)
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
        self.worker.cancel()
        self._shown = self._requested
        self._publish_inputs(RunInput('reset', self._now_ns()))
        self._publish_progress(force=True)
        response.success = True
        response.message = f'run reset: {n} dwell record(s) forgotten'
        self.get_logger().info(response.message)
        return response

    # ------------------------------------------------------------------ outputs

    def _publish_inputs(self, entry: RunInput) -> None:
        self.inputs_pub.publish(String(data=entry.to_yaml()))

    def _publish_dwell_stats(self, record: DwellRecord) -> None:
        series = monitoring.dwell_stats(record, self.config['frame_id'])
        if series is not None:
            self.dwell_stats_pub.publish(joint_state(series))

    def _publish_estimate(self, seq: int, result: CalibrationResult, final: bool,
                          seconds: float) -> None:
        self._shown = seq
        series = monitoring.estimate_series(result, final, seconds, self._now_ns(),
                                            self.config['frame_id'])
        for key, value in series.items():
            self.estimate_pubs[key].publish(joint_state(value))

    def _publish_status(self, status: RunStatus) -> None:
        self.status_pub.publish(String(data=status.to_yaml()))
        self.progress_pub.publish(joint_state(monitoring.progress(status, self._now_ns())))

    def _status(self) -> RunStatus:
        watch, wall = self.clock_watch, time.monotonic()
        stalled = watch.stalled_s(wall) if watch and watch.state == 'stalled' else None
        return replace(self.logic.status(), estimates=self.estimates,
                       level_arcsec=list(self.config['level_arcsec']),
                       error=self.last_error or None, clock_stalled_s=stalled)

    def _publish_progress(self, force: bool = False) -> None:
        status = self._status()
        nxt = self.logic.next_angle()
        request = int(status.face_request or 0)
        key = {'state': status.state, 'done': status.done, 'face': status.face,
               'error': self.last_error, 'estimates': self.estimates,
               'clock_stalled': status.clock_stalled_s is not None}
        if force or key != self._last_published.get('status'):
            self._publish_status(status)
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

    def _on_clock_watch(self) -> None:
        """Judge /clock on the steady clock: log, report and clear a stall (sim time only)."""
        watch, wall = self.clock_watch, time.monotonic()
        assert watch is not None
        log = self.get_logger()
        for event in watch.update(self._now_ns(), wall):
            if event.state == 'stalled':
                log.warning(f'/clock has not advanced for {event.wall_s:.1f} wall s (stuck at '
                            f'{event.clock_s:.3f} s): the run is paused until it does')
            else:
                log.warning(f'/clock advancing again after {event.wall_s:.1f} wall s (at '
                            f'{event.clock_s:.3f} s); the run goes on')
                self._publish_clock_diagnostics(diagnostics.OK, f'running again after '
                                                f'{event.wall_s:.1f} wall s stalled', wall)
            self._publish_progress(force=True)
        if watch.state == 'stalled':
            stalled = watch.stalled_s(wall)
            log.warning(f'/clock stalled: not advanced for {stalled:.1f} wall s',
                        throttle_duration_sec=5.0)
            self._publish_status(self._status())
            self._publish_clock_diagnostics(
                diagnostics.WARN, f'/clock has not advanced for {stalled:.1f} wall s', wall)
        elif watch.waiting_s(wall) >= watch.threshold_s:
            waited = watch.waiting_s(wall)
            log.warning(f'no /clock received in {waited:.1f} wall s (use_sim_time is true)',
                        throttle_duration_sec=5.0)
            self._publish_clock_diagnostics(
                diagnostics.WARN, f'no /clock received in {waited:.1f} wall s', wall)

    def _publish_clock_diagnostics(self, level: bytes, message: str, wall: float) -> None:
        watch = self.clock_watch
        assert watch is not None
        values = {'state': watch.state, 'stalled_wall_s': f'{watch.stalled_s(wall):.3f}',
                  'threshold_wall_s': watch.threshold_s, 'stalls': watch.stalls,
                  'clock_s': 'none' if watch.clock_ns is None else f'{watch.clock_ns / 1e9:.3f}'}
        self.diag_pub.publish(diagnostics.array(self, diagnostics.status(
            'bacal_estimator: clock', level, message, values, hardware_id='bacal_estimator')))

    def close(self) -> None:
        """Stop the interim-estimate thread (after the estimate in progress)."""
        self.worker.stop()

    def _on_timer(self) -> None:
        status = self._status()
        self._publish_status(status)
        level, message = diagnostics.OK, status.state
        if self.last_error or self.journal_error:
            level, message = diagnostics.ERROR, self.last_error or self.journal_error
        elif status.state == 'waiting_for_data':
            level = diagnostics.WARN
        doc = status.to_dict()
        values = {k: doc[k] for k in ('state', 'face', 'positions_done', 'positions_total',
                                      'dwells_accepted', 'dwells_rejected', 'estimates')}
        values.update(status.warnings)
        self.diag_pub.publish(diagnostics.array(self, diagnostics.status(
            'bacal_estimator: run', level, message, values, hardware_id='bacal_estimator')))


def main(args: list[str] | None = None) -> int:
    """Run the estimator; status 2 with one line on stderr for a bad parameter or journal."""
    return run_node('estimator', EstimatorNode, args, errors=(JournalError,),
                    close=EstimatorNode.close)


if __name__ == '__main__':
    sys.exit(main())
