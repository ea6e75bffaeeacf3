"""A run session: the supervised graph plus a small rclpy node that follows it.

Shared by ``demo`` (virtual stand) and ``run`` (hardware). The session leases a ROS_DOMAIN_ID
(or takes the user's), starts the children through the supervisor with their logs in
``DIR/logs``, brings the lifecycle drivers to active, shows ``/bacal/run/status`` in the
progress view, waits for ``/bacal/estimator/result`` and the estimator's ``calibration.yaml``,
and stops everything in order on exit — also on Ctrl-C or an error: the estimator, drivers and
virtual stand first, the recorder last, so the recording keeps every message.
"""

import os
from pathlib import Path
import signal
import time
from typing import Any, Callable, Mapping

from diagnostic_msgs.msg import DiagnosticArray
import rclpy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from bacal_bringup.activation import activate_drivers, ActivationError
from bacal_bringup.graph import driver_configs, NodeCommand
from bacal_bringup.progress import ProgressView
from bacal_bringup.supervisor import choose_domain_id, Supervisor, SupervisorError
from bacal_core.files.truth import read_truth, TruthError
from bacal_core.recording.writer import DISK_FULL_EXIT
from bacal_core.report.content import from_calibration, load_calibration, ReportError
from bacal_core.report.render import write_report
from bacal_core.report.sections import summary_line
from bacal_core.run import topics
from bacal_core.run.status import RunStatus, StatusError
from bacal_ros import qos
from bacal_ros.host import HostError, installed_executable
from bacal_ros.main import StopRequest
from bacal_ros.qos import LATCHED


class SessionError(RuntimeError):
    """The run cannot go on; the message says what failed and where its log is.

    ``exit_code`` is the front door's status for it: 1, or `DISK_FULL_EXIT` when the recorder
    stopped because its disk is full.
    """

    def __init__(self, message: str, exit_code: int = 1) -> None:
        super().__init__(message)
        self.exit_code = exit_code


class Interrupt(StopRequest):
    """
    The stop request of ``demo`` and ``run``: SIGINT, SIGTERM (``kill``, a CI time-out), SIGHUP.

    Recorded as every node's `StopRequest` records it, and checked by every `RunSession.spin`
    (a KeyboardInterrupt raised while Python runs a finaliser is printed and dropped). Outside
    rclpy calls it also raises KeyboardInterrupt at once, so that an operator prompt or a wait
    ends too; while ``deferred`` (inside ``spin_once``, where the raise would surface from
    rclpy's message conversion as another error) `RunSession.spin` raises it on return.
    """

    def __init__(self) -> None:
        super().__init__()
        self.deferred = False

    def install(self) -> None:
        """Handle SIGINT, SIGTERM and SIGHUP (terminal closed) from now on."""
        super().install()
        signal.signal(signal.SIGHUP, self._handler)

    def _handler(self, signum: int, frame: Any) -> None:
        super()._handler(signum, frame)
        if not self.deferred:
            raise KeyboardInterrupt


#: The front door's stop request; ``demo`` and ``run`` install it first thing.
STOP = Interrupt()


def shipped_driver_configs() -> dict[str, Path]:
    """Return the drivers' installed parameter files (``turntable``, ``accel``)."""
    from ament_index_python.packages import get_package_share_directory
    configs = driver_configs(lambda package: Path(get_package_share_directory(package)))
    for path in configs.values():
        if not path.is_file():
            raise SessionError(f'{path} is not installed; run ./bacal build')
    return configs


class RunSession:
    """Start, follow and stop one run; use as a context manager.

    Parameters
    ----------
    out : Path
        Run directory (logs, recording, calibration, report).
    view : ProgressView
        Where progress and messages go.
    lookup : callable, optional
        ``(package, executable) -> Path``; the ament index by default.
    """

    def __init__(self, out: Path, view: ProgressView,
                 lookup: Callable[[str, str], Path] = installed_executable) -> None:
        self.out = Path(out)
        self.view = view
        self.lookup = lookup
        self.domain_id, self._lease = choose_domain_id(os.environ)
        env = dict(os.environ)
        env['ROS_DOMAIN_ID'] = str(self.domain_id)
        env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        env['PYTHONUNBUFFERED'] = '1'
        self.supervisor = Supervisor(self.out / 'logs', env)
        self.result_text: str | None = None
        self._child_of_node: dict[str, str] = {}
        self._commands: dict[str, NodeCommand] = {}
        self.rejected_status = 0
        self._stopped = False
        rclpy.init(domain_id=self.domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('bacal_run_session')
        self.node.create_subscription(String, topics.STATUS, self._on_status, LATCHED)
        self.node.create_subscription(String, topics.RESULT, self._on_result, LATCHED)

    # ------------------------------------------------------------------ context manager

    def __enter__(self) -> 'RunSession':
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_graph()
        self.node.destroy_node()
        rclpy.try_shutdown()
        if self._lease is not None:
            self._lease.release()

    # ------------------------------------------------------------------ callbacks

    def _on_status(self, msg: String) -> None:
        try:
            status = RunStatus.parse(msg.data)
        except StatusError as exc:
            self.rejected_status += 1
            if self.rejected_status in (1, 10, 100) or self.rejected_status % 1000 == 0:
                self.view.message(f'warning: status message #{self.rejected_status} not shown: '
                                  f'{exc}')
            return
        self.view.update(status)

    def _on_result(self, msg: String) -> None:
        self.result_text = msg.data

    # ------------------------------------------------------------------ steps

    def start(self, command: NodeCommand) -> None:
        """Start one process of the graph."""
        try:
            again = (command.argv(self.lookup, restart=True)
                     if command.restart_parameters is not None else None)
            self.supervisor.start(command.name, command.argv(self.lookup), command.stop_rank,
                                  restart_argv=again, max_restarts=command.max_restarts)
        except (HostError, SupervisorError) as exc:
            raise SessionError(str(exc)) from None
        self._commands[command.name] = command
        if command.node_name:
            self._child_of_node[command.node_name] = command.name

    def spin(self, seconds: float) -> None:
        """Process callbacks for ``seconds`` and fail if a child died meanwhile."""
        deadline = time.monotonic() + seconds
        while True:
            if STOP:
                raise KeyboardInterrupt
            STOP.deferred = True
            try:
                rclpy.spin_once(self.node,
                                timeout_sec=min(0.1, max(0.0, deadline - time.monotonic())))
            finally:
                STOP.deferred = False
            if STOP:
                raise KeyboardInterrupt
            self.check_children()
            if time.monotonic() >= deadline:
                return

    def check_children(self) -> None:
        """Restart a restartable child that died; raise SessionError naming any other.

        A child is restarted as its command's `NodeCommand.restarts_after` decides (the
        recorder and the estimator, with `graph.RESUME`, up to ``max_restarts`` times each),
        with one message naming the status and the log; any other child that exits on its own,
        or one restarted too often, ends the run with its log's tail.
        """
        for child in self.supervisor.exited():
            lines = [ln.strip() for ln in self.supervisor.log_tail(child.name, 40).splitlines()
                     if ln.strip()]
            last = f': {lines[-1]}' if lines else ''
            if child.returncode == DISK_FULL_EXIT:
                raise SessionError(f'{lines[-1] if lines else child.name + " failed"}; the run '
                                   'is stopped, everything recorded until then is kept (see '
                                   f'{child.log_path})', exit_code=DISK_FULL_EXIT)
            code, command = child.returncode, self._commands[child.name]
            if code is not None and command.restarts_after(code, child.restarts):
                try:
                    self.supervisor.restart(child)
                except SupervisorError as exc:
                    raise SessionError(f'{child.name} exited with status {code}{last}; '
                                       f'{exc}; every other process was stopped') from None
                self.view.message(f'warning: {child.name} exited with status {code}; '
                                  f'restarted ({child.restarts} of {child.max_restarts}, see '
                                  f'{child.log_path})')
                continue
            raise SessionError(f'{child.name} exited with status {child.returncode}{last} '
                               f'(see {child.log_path}); every other process was stopped')

    def wait_for_paths(self, paths: dict[str, Path], timeout: float) -> dict[str, Path]:
        """Wait until every path exists (ptys, files written by a child); return them."""
        deadline = time.monotonic() + timeout
        while True:
            missing = [k for k, p in paths.items() if not p.exists()]
            if not missing:
                return paths
            if time.monotonic() > deadline:
                raise SessionError(f'{", ".join(missing)} did not appear within {timeout:g} s '
                                   f'({", ".join(str(paths[k]) for k in missing)})')
            self.spin(0.1)

    def wait_for_data(self, timeout: float) -> None:
        """Wait until both drivers publish data; else name the driver and its link state.

        A driver whose port cannot be opened stays active and retries it with backoff (a
        controller may come up after the stand PC); the operator is told here instead of
        waiting at the first position for readings that never come.
        """
        sources = {'turntable_driver': (JointState, topics.ANGLE),
                   'accel_driver': (Imu, topics.SPECIFIC_FORCE)}
        seen: set[str] = set()
        link: dict[str, str] = {}

        def on_diagnostics(msg: DiagnosticArray) -> None:
            for status in msg.status:
                name = status.name.split(':')[0].lstrip('/')
                if name in sources:
                    link[name] = status.message

        def on_data(name: str) -> Callable[[Any], None]:
            return lambda _msg: seen.add(name)

        subscriptions = [self.node.create_subscription(kind, topic, on_data(name), qos.DATA)
                         for name, (kind, topic) in sources.items()]
        subscriptions.append(self.node.create_subscription(
            DiagnosticArray, topics.DIAGNOSTICS, on_diagnostics, qos.DIAGNOSTICS))
        try:
            deadline = time.monotonic() + timeout
            while len(seen) < len(sources):
                if time.monotonic() > deadline:
                    name = next(n for n in sources if n not in seen)
                    state = link.get(name, 'no diagnostics either')
                    raise SessionError(f'/{name} published no data within {timeout:g} s: '
                                       f'{state}')
                self.spin(0.1)
        finally:
            for subscription in subscriptions:
                self.node.destroy_subscription(subscription)

    def activate_drivers(self, names: tuple[str, ...], timeout: float,
                         listeners: Mapping[str, tuple[str, ...]] | None = None) -> None:
        """Bring the lifecycle drivers to active (`bacal_bringup.activation.activate_drivers`).

        Parameters
        ----------
        names : tuple of str
            Lifecycle node names.
        timeout : float
            Wall seconds for each step.
        listeners : dict, optional
            Topic → node names that must have subscribed to it before the drivers go active.
        """
        try:
            activate_drivers(self.node, self.spin, names, timeout, listeners,
                             on_active=lambda name: self.view.message(f'{name}: active'))
        except ActivationError as exc:
            logs = self.out / 'logs'
            if not exc.driver:
                raise SessionError(f'{exc}; see {logs}') from None
            child = self._child_of_node.get(exc.driver, exc.driver)
            time.sleep(0.2)  # let the node's error line reach its log
            lines = [ln.strip() for ln in self.supervisor.log_tail(child, 5).splitlines()
                     if ln.strip()]
            last = f': {lines[-1]}' if lines else ''
            raise SessionError(f'{exc}{last} (see {logs / (child + ".log")})') from None

    def wait_for_calibration(self, timeout: float) -> Path:
        """Wait for the estimator's result and its ``calibration.yaml``; return the path."""
        deadline = time.monotonic() + timeout
        path = self.out / 'calibration.yaml'
        while self.result_text is None or not path.is_file():
            if time.monotonic() > deadline:
                what = ('no result on ' + topics.RESULT if self.result_text is None
                        else f'{path} was not written')
                raise SessionError(f'{what} within {timeout:g} s; see {self.out / "logs"}')
            self.spin(0.2)
        return path

    def stop_graph(self) -> None:
        """Stop every child: rank 0 first, the recorder last (idempotent)."""
        if self._stopped:
            return
        self._stopped = True
        self.view.close()
        # A second Ctrl-C must not cut the recorder's shutdown short; stop() has time-outs.
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            if any(c.returncode is None for c in self.supervisor.children):
                self.view.message('stopping the graph (the recorder last) ...')
            codes = self.supervisor.stop(timeout=15.0)
        finally:
            signal.signal(signal.SIGINT, previous)
        bad = {n: c for n, c in codes.items() if c not in (0, -2, 130)}
        if bad:
            self.view.message('exit status: ' + ', '.join(f'{n} {c}' for n, c in bad.items())
                              + f' (logs in {self.out / "logs"})')

    def write_report(self, truth: Path | None = None) -> list[Path]:
        """Write ``report.html`` and ``report.md`` from ``calibration.yaml`` (and the truth)."""
        try:
            written = write_report(self.out / 'calibration.yaml', self.out / 'report.html',
                                   truth=truth)
            data = from_calibration(load_calibration(self.out / 'calibration.yaml'),
                                    None if truth is None else read_truth(truth))
        except (ReportError, TruthError) as exc:
            raise SessionError(f'report: {exc}') from None
        self.view.message(f'calibration {summary_line(data)}')
        return written

    def list_outputs(self, report: Path, truth: Path | None = None) -> None:
        """Show where the recording, calibration, report, truth (if given) and logs are."""
        rows = [('recording', self.out / 'recording'),
                ('calibration', self.out / 'calibration.yaml'), ('report', report)]
        if truth is not None:
            rows.append(('truth', truth))
        rows.append(('logs', self.out / 'logs'))
        for label, path in rows:
            self.view.message(f'  {label:12s} {path}')
