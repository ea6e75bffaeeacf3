"""Turntable driver: a lifecycle node that polls the table and publishes its angle.

configure
    read the parameters, pick the dialect, open the port (pyserial ``serial_for_url``: device
    paths, ptys, ``socket://``) and identify the table. A port that cannot be opened or a table
    that does not answer is a link failure, retried with backoff, not a configure failure (the
    stand PC may be up before the table controller); bad parameters fail the transition.
activate
    poll at ``poll_rate_hz`` (node clock: per simulated second under ``use_sim_time``), publish
    ``/bacal/turntable/angle`` and accept targets on ``/bacal/turntable/target``.
deactivate
    stop polling; a move in progress is stopped.
cleanup / shutdown
    close the port.

With ``autostart`` the node configures and activates itself at start (``bacal_ros.main``), so
it runs as a plain process; otherwise a lifecycle manager drives it.

Readings are ``sensor_msgs/JointState`` with ``name: ["turntable"]`` (fixed by the contract, so
not a parameter) and an empty ``header.frame_id`` (joint states carry no frame), published
reliable with a deep history (``bacal_ros.qos.DATA``): a reliable writer keeps only that many
samples for a reader that lags, and the estimator and the recorder must both receive every
reading, or a replay would decide on other data than the live run. ``header.stamp`` is the
node clock at the middle of the MEAS? transaction. Whether the table is motorised is not
configured but read from the controller (STAT? bit 1) and reported; ``allow_move`` can forbid
motion on a motorised table.

A table without a data link (``protocol: bacal-display/1``, :mod:`bacal_turntable.display`) is
read by the operator: the port is then the pty the operator's readings are typed into, nothing is
sent, each poll takes the lines that arrived and publishes the newest reading (``velocity`` 0) or,
when none came, the last one again (``velocity`` NaN); before the first reading nothing is
published, and targets are refused.

``/diagnostics`` is published from configure on, every ``diagnostics_period_s`` of wall time,
with the link state, the counters and the device identity. Reconnect attempts run on wall time
too: they are about the physical port, not the simulated stand.
"""

import math
import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecyclePublisher, LifecycleState, TransitionCallbackReturn
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription
from rclpy.time import Time
from rclpy.timer import Timer
from sensor_msgs.msg import JointState
import serial
from std_msgs.msg import Float64

from bacal_core.run import topics
from bacal_core.spec import ParameterSpec
from bacal_ros import diagnostics, params, qos
from bacal_ros.driver import DriverNode
from bacal_ros.link import LinkMonitor, PORT
from bacal_ros.main import autostart, run_node
from bacal_turntable.codec import (DeviceError, dialect_names, FramingError, get_dialect, Identity,
                                   Measurement, ProtocolError, ReadingCodec, ReadingStream,
                                   ReplyTimeout, Status, TableClient, TableCodec)

JOINT_NAME = 'turntable'
TARGET_LIMIT_RAD = 2.0 * math.pi
THROTTLE_S = 5.0
LINK_CHECK_S = 0.05
#: Failure kinds of a request/reply link (the keys of ``LinkMonitor.errors``).
FAILURE_KINDS = ('timeout', 'reply', 'device', 'framing', PORT)

#: Every parameter is read-only: the link is set up in configure (cleanup + configure to change).
PARAMETERS = (
    ParameterSpec('port', 'string', '', 'serial port of the table controller: a device path or '
                  'a pyserial URL (socket://host:port, loop://); required'),
    ParameterSpec('baud_rate', 'integer', 115200, 'baud rate of the serial line, bit/s '
                  '(ignored by socket:// URLs)', 'bit/s', 50, 4_000_000),
    ParameterSpec('protocol', 'string', 'bacal-scpi/1', 'dialect of the table controller '
                  f'(known: {", ".join(dialect_names())})'),
    ParameterSpec('poll_rate_hz', 'double', 20.0, 'rate of MEAS? polls, Hz of the node clock '
                  '(simulated seconds under use_sim_time)', 'Hz', 0.1, 1000.0),
    ParameterSpec('timeout_s', 'double', 0.2, 'read and write timeout of one transaction, s '
                  '(wall time)', 's', 0.001, 10.0),
    ParameterSpec('reconnect_min_s', 'double', 0.5, 'first delay before reopening a port that '
                  'could not be opened or dropped, s (wall time); doubles per failed attempt',
                  's', 0.01, 60.0),
    ParameterSpec('reconnect_max_s', 'double', 10.0, 'cap of the doubling reconnect delay, s '
                  '(wall time); at least reconnect_min_s', 's', 0.01, 600.0),
    ParameterSpec('max_failures', 'integer', 3, 'consecutive failed polls (timeouts, bad or '
                  'error replies) that drop the link; a port error drops it at once', '', 1, 100),
    ParameterSpec('allow_move', 'bool', True, 'accept targets on /bacal/turntable/target; moves '
                  'are sent only when the table reports itself motorised and remote (STAT? '
                  'bits 1, 3)'),
    ParameterSpec('diagnostics_period_s', 'double', 1.0, 'period of /diagnostics, s (wall time)',
                  's', 0.05, 60.0),
    ParameterSpec('autostart', 'bool', False, 'configure and activate at start, for running '
                  'without a lifecycle manager (tests, demo); false: wait for '
                  '/turntable_driver/change_state'),
)


class TurntableNode(DriverNode):
    """Lifecycle driver of the rotary table: port in configure, polling while active."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('turntable_driver', **kwargs)
        self.params = params.declare(self, PARAMETERS)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._codec: TableCodec | ReadingCodec | None = None
        self._port: serial.SerialBase | None = None
        self._client: TableClient | None = None
        self._stream: ReadingStream | None = None
        self._held: Measurement | None = None
        self._link: LinkMonitor | None = None
        self._identity: Identity | None = None
        self._status: Status | None = None
        self._angle_deg = math.nan
        self._angle_pub: LifecyclePublisher | None = None
        self._diag_pub: Publisher | None = None
        self._target_sub: Subscription | None = None
        self._poll_timer: Timer | None = None
        self._link_timer: Timer | None = None
        self._diag_timer: Timer | None = None
        self._targets_accepted = 0
        self._targets_rejected = 0
        self._last_rejection = ''
        self._stale_lines = 0
        self._polls_without_clock = 0

    # --- lifecycle ------------------------------------------------------------------------

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        p = self.params
        try:
            if not p['port']:
                raise ValueError('port is empty: set it to the device path or URL of the table')
            self._codec = get_dialect(p['protocol'])
            self._link = LinkMonitor(p['reconnect_min_s'], p['reconnect_max_s'],
                                     p['max_failures'], FAILURE_KINDS)
        except ValueError as exc:
            self.get_logger().error(f'configure failed: {exc}')
            return TransitionCallbackReturn.FAILURE
        self._angle_pub = self.create_lifecycle_publisher(JointState, topics.ANGLE, qos.DATA)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                               qos.DIAGNOSTICS)
        self._link_timer = self.create_timer(LINK_CHECK_S, self._check_link, clock=self._steady)
        self._diag_timer = self.create_timer(p['diagnostics_period_s'], self._publish_diagnostics,
                                             clock=self._steady)
        self._connect()
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._target_sub = self.create_subscription(Float64, topics.TARGET, self._on_target,
                                                    qos.COMMAND)
        self._poll_timer = self.create_timer(1.0 / self.params['poll_rate_hz'], self._poll)
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_polling()
        if self._client is not None and self._status is not None and self._status.moving:
            try:
                self._client.stop()
                self.get_logger().info('deactivated: stopped the move in progress')
            except (ProtocolError, serial.SerialException, OSError) as exc:
                self.get_logger().warning(f'deactivated: could not stop the move: {exc}')
        return super().on_deactivate(state)

    def _stop_polling(self) -> None:
        if self._poll_timer is not None:
            self.destroy_timer(self._poll_timer)
            self._poll_timer = None
        if self._target_sub is not None:
            self.destroy_subscription(self._target_sub)
            self._target_sub = None

    def release(self) -> None:
        """Stop polling, close the port, remove the timers and publishers."""
        self._stop_polling()
        for timer in (self._link_timer, self._diag_timer):
            if timer is not None:
                self.destroy_timer(timer)
        self._link_timer = self._diag_timer = None
        self.close_port()
        if self._angle_pub is not None:
            self.destroy_lifecycle_publisher(self._angle_pub)
            self._angle_pub = None
        if self._diag_pub is not None:
            self.destroy_publisher(self._diag_pub)
            self._diag_pub = None

    # --- link -----------------------------------------------------------------------------

    def close_port(self) -> None:
        """Close the port if it is open (the link monitor is not told: this is not a failure)."""
        if self._port is not None:
            try:
                self._port.close()
            except (serial.SerialException, OSError):
                pass
        self._port = None
        self._client = None
        self._stream = None

    def _connect(self) -> None:
        assert self._link is not None and self._codec is not None
        p = self.params
        self.close_port()
        try:
            self._port = serial.serial_for_url(p['port'], baudrate=p['baud_rate'],
                                               timeout=p['timeout_s'],
                                               write_timeout=p['timeout_s'])
            if isinstance(self._codec, ReadingCodec):
                self._stream = ReadingStream(self._port, self._codec)
                self._identity, self._status = self._codec.identity, Status()
            else:
                self._client = TableClient(self._port, self._codec)
                self._client.resync()
                self._identity = self._client.identify()
                self._status = self._client.status()
        except (ProtocolError, serial.SerialException, OSError, ValueError) as exc:
            self.close_port()
            delay = self._link.open_failed(f'{_failure_kind(exc)}: {p["port"]}: {exc}',
                                           time.monotonic())
            self.get_logger().warning(
                f'cannot connect to the table on {p["port"]}: {exc}; retrying in {delay:g} s '
                f'(attempt {self._link.open_failures})', throttle_duration_sec=THROTTLE_S)
            return
        self._link.connected()
        kind = 'motorised' if self._status.motorised else 'manual'
        self.get_logger().info(
            f'{"reconnected" if self._link.reconnects else "connected"} to '
            f'{self._identity.maker} {self._identity.model} s/n {self._identity.serial} '
            f'(firmware {self._identity.firmware}) on {p["port"]}, {kind} table, '
            f'dialect {self._codec.name}')

    def _check_link(self) -> None:
        if self._link is not None and self._link.due(time.monotonic()):
            self._connect()

    def _failure(self, exc: Exception) -> None:
        assert self._link is not None
        kind = _failure_kind(exc)
        dropped = self._link.failed(kind, str(exc), time.monotonic())
        if dropped:
            self.close_port()
            self.get_logger().warning(
                f'turntable link dropped ({kind}: {exc}); reconnecting in '
                f'{self._link.wait_s(time.monotonic()):.2g} s',
                throttle_duration_sec=THROTTLE_S)
        else:
            self.get_logger().warning(f'turntable {kind} error: {exc} '
                                      f'({self._link.errors[kind]} so far)',
                                      throttle_duration_sec=THROTTLE_S)
            if self._client is not None:
                try:
                    self._client.resync()
                except (serial.SerialException, OSError):
                    pass

    # --- polling and targets --------------------------------------------------------------

    def _poll(self) -> None:
        if self._link is None or not self._link.up:
            return
        before = self.get_clock().now()
        if before.nanoseconds == 0:
            self._polls_without_clock += 1
            self.get_logger().warning('use_sim_time is set but no /clock has arrived: not '
                                      'polling, a reading cannot be stamped',
                                      throttle_duration_sec=THROTTLE_S)
            return
        if self._stream is not None:
            self._poll_stream(before)
            return
        if self._client is None:
            return
        try:
            reading = self._client.measure()
        except (ProtocolError, serial.SerialException, OSError) as exc:
            self._failure(exc)
            return
        after = self.get_clock().now()
        self._link.succeeded()
        self._stale_lines = self._client.stale_lines
        self._status = reading.status
        self._angle_deg = reading.angle_deg
        if reading.status.fault:
            self.get_logger().warning('the table reports a fault (STAT? bit 2)',
                                      throttle_duration_sec=THROTTLE_S)
        middle = before.nanoseconds + max(0, after.nanoseconds - before.nanoseconds) // 2
        self._publish(Time(nanoseconds=middle, clock_type=after.clock_type), reading.angle_deg,
                      reading.velocity_deg_s)

    def _poll_stream(self, now: Time) -> None:
        fresh = False
        while self._stream is not None:
            try:
                reading = self._stream.read()
            except (ProtocolError, serial.SerialException, OSError) as exc:
                self._failure(exc)
                continue
            if reading is None:
                break
            assert self._link is not None
            self._link.succeeded()
            self._held, fresh = reading, True
            self._angle_deg = reading.angle_deg
        if self._held is not None:
            self._publish(now, self._held.angle_deg,
                          self._held.velocity_deg_s if fresh else math.nan)

    def _publish(self, stamp: Time, angle_deg: float, velocity_deg_s: float) -> None:
        msg = JointState()
        msg.header.stamp = stamp.to_msg()
        msg.name = [JOINT_NAME]
        msg.position = [math.radians(angle_deg)]
        msg.velocity = [math.radians(velocity_deg_s)]
        assert self._angle_pub is not None
        self._angle_pub.publish(msg)

    def _reject(self, reason: str) -> None:
        self._targets_rejected += 1
        self._last_rejection = reason
        self.get_logger().warning(f'target rejected: {reason} ({self._targets_rejected} '
                                  f'rejected so far)', throttle_duration_sec=THROTTLE_S)

    def _on_target(self, msg: Float64) -> None:
        target = msg.data
        if not (math.isfinite(target) and abs(target) <= TARGET_LIMIT_RAD):
            self._reject(f'target {target!r} rad is not a finite angle within ±2π')
            return
        if not self.params['allow_move']:
            self._reject(f'target {target:.6f} rad: allow_move is false')
            return
        if isinstance(self._codec, ReadingCodec):
            self._reject(f'target {target:.6f} rad: the table is read by the operator '
                         f'({self._codec.name}); turn it by hand')
            return
        if self._client is None or self._link is None or not self._link.up:
            self._reject(f'target {target:.6f} rad: the link is down')
            return
        if self._status is None or not self._status.motorised:
            self._reject(f'target {target:.6f} rad: the table is manual (STAT? bit 1 clear); '
                         f'turn it by hand')
            return
        if not self._status.remote:
            self._reject(f'target {target:.6f} rad: the table is in local mode (STAT? bit 3 '
                         f'clear)')
            return
        try:
            self._client.move(math.degrees(target))
        except DeviceError as exc:
            self._reject(f'target {target:.6f} rad: the table refused MOVE: {exc}')
            return
        except (ProtocolError, serial.SerialException, OSError) as exc:
            self._reject(f'target {target:.6f} rad: {exc}')
            self._failure(exc)
            return
        self._targets_accepted += 1
        self.get_logger().info(f'moving to {math.degrees(target):.6f} deg')

    # --- diagnostics ----------------------------------------------------------------------

    def _publish_diagnostics(self) -> None:
        if self._diag_pub is None or self._link is None:
            return
        link = self._link
        if not link.up:
            level = diagnostics.ERROR
            message = (f'link down: {link.last_error}; next attempt in '
                       f'{link.wait_s(time.monotonic()):.1f} s')
        elif self._status is not None and self._status.fault:
            level, message = diagnostics.WARN, 'connected; the table reports a fault'
        else:
            level, message = diagnostics.OK, 'connected'
        values: dict[str, object] = {'port': self.params['port'],
                                     'protocol': self.params['protocol'],
                                     'state': link.state, 'active': self._poll_timer is not None}
        if self._identity is not None:
            values.update(maker=self._identity.maker, model=self._identity.model,
                          serial=self._identity.serial, firmware=self._identity.firmware)
        if self._status is not None:
            values.update({name: getattr(self._status, name)
                           for name in ('motorised', 'moving', 'fault', 'remote')})
        values.update({
            'angle_deg': f'{self._angle_deg:.8f}',
            'angle_resolution_arcsec': (f'{self._codec.angle_resolution_deg * 3600.0:.2g}'
                                        if self._codec is not None else ''),
            'readings': link.readings,
            'connects': link.connects,
            'reconnects': link.reconnects,
            'link_drops': link.drops,
            'open_failures': link.open_failures,
            'consecutive_failures': link.consecutive_failures,
            **{f'errors_{kind}': count for kind, count in link.errors.items()},
            'stale_lines': self._stale_lines,
            'polls_without_clock': self._polls_without_clock,
            'targets_accepted': self._targets_accepted,
            'targets_rejected': self._targets_rejected,
            'last_rejection': self._last_rejection,
            'last_error': link.last_error,
            'reconnect_delay_s': f'{link.delay_s:g}',
        })
        self._diag_pub.publish(diagnostics.array(self, diagnostics.status(
            f'{self.get_name()}: turntable link', level, message, values,
            hardware_id=self._identity.serial if self._identity else '')))


def _failure_kind(exc: Exception) -> str:
    """Return the failure kind (one of ``FAILURE_KINDS``) an exception of a transaction is."""
    if isinstance(exc, ReplyTimeout):
        return 'timeout'
    if isinstance(exc, DeviceError):
        return 'device'
    if isinstance(exc, FramingError):
        return 'framing'
    if isinstance(exc, ProtocolError):
        return 'reply'
    return PORT


def _start(node: TurntableNode) -> bool:
    return not node.params['autostart'] or autostart(node)


def main(args: list[str] | None = None) -> int:
    """Run the driver until SIGINT or SIGTERM; with ``autostart`` configure and activate first."""
    return run_node('turntable_driver', TurntableNode, args, start=_start,
                    close=TurntableNode.close_port)


if __name__ == '__main__':
    sys.exit(main())
