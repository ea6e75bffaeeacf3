"""Lifecycle node of the accelerometer block: frames in, averaged specific force out.

A reader thread reads everything the port has (pyserial ``serial_for_url``: real ports,
``socket://``, ptys), decodes it with :class:`bacal_accel.protocol.FrameDecoder`, cuts the
frames into windows with :class:`bacal_accel.averaging.WindowAccumulator` and publishes each
clean window on ``/bacal/accel/specific_force`` (``sensor_msgs/Imu``, contract
ARCHITECTURE.md §4.1). Windows with a sequence gap or a rejected status bit are dropped and
counted on ``/diagnostics``, never published. A lost port is reopened with exponential backoff.

Lifecycle: ``on_configure`` reads the parameters and opens the port (the reader thread starts
and keeps the link statistics live); ``on_activate`` starts windowing and publishing;
``on_deactivate`` stops them; ``on_cleanup`` closes the port. With ``autostart`` the node
configures and activates itself, so it runs as a plain process.
"""

import signal
import threading

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.time import Time
from sensor_msgs.msg import Imu
import serial

from bacal_accel.averaging import (COVARIANCE_METHODS, DEFAULT_REJECT_MASK, Window,
                                   WindowAccumulator, WindowStats)
from bacal_accel.backoff import Backoff
from bacal_accel.protocol import check_scale, FrameDecoder, Received

SPECIFIC_FORCE_TOPIC = '/bacal/accel/specific_force'
RAW_TOPIC = '/bacal/accel/raw'
DIAGNOSTICS_TOPIC = '/diagnostics'
PROTOCOL_NAME = 'bacal-frame/1'
READ_TIMEOUT_S = 0.05
SPIN_TIMEOUT_S = 0.1

SPECIFIC_FORCE_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def _float_range(low: float, high: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=low, to_value=high, step=0.0)]


def _int_range(low: int, high: int) -> list[IntegerRange]:
    return [IntegerRange(from_value=low, to_value=high, step=1)]


# name -> (default, description, extra descriptor fields); every parameter is read-only: the
# link and the windows are set up in on_configure, change them with cleanup + configure.
PARAMETERS = {
    'port': ('/dev/ttyUSB1', 'serial port or pyserial URL of the block electronics', {}),
    'baud_rate': (921600, 'baud rate of the serial line, bit/s (ignored by ptys and sockets)',
                  {'integer_range': _int_range(1200, 20_000_000)}),
    'sample_rate_hz': (100.0, 'frame rate of the device in device time, Hz',
                       {'floating_point_range': _float_range(1.0, 100000.0)}),
    'window_s': (1.0, 'averaging window in device time, s (window_s * sample_rate_hz frames)',
                 {'floating_point_range': _float_range(0.001, 3600.0)}),
    'scale_mps2_per_lsb': (1e-7, 'nominal scale of the channel outputs, m/s^2 per LSB',
                           {'floating_point_range': _float_range(1e-12, 1.0)}),
    'frame_id': ('accel_block', 'header.frame_id of the published messages: the block frame',
                 {}),
    'covariance_method': ('batch_means', 'covariance of the window mean: batch_means '
                          '(consistent for correlated noise) or white (sample covariance / n)',
                          {'additional_constraints': 'one of: ' + ', '.join(COVARIANCE_METHODS)}),
    'n_batches': (10, 'batches per window for covariance_method batch_means',
                  {'integer_range': _int_range(2, 1000)}),
    'reject_status_mask': (DEFAULT_REJECT_MASK, 'status bits that keep a window from being '
                           'published (bit 0-2 over-range x/y/z, 3 temperature not settled, '
                           '7 self-test fault)', {'integer_range': _int_range(0, 255)}),
    'publish_raw': (False, 'also publish every frame on /bacal/accel/raw (m/s^2)', {}),
    'reconnect_initial_s': (0.2, 'first delay before reopening a lost port, s (wall time)',
                            {'floating_point_range': _float_range(0.01, 60.0)}),
    'reconnect_max_s': (5.0, 'largest delay between attempts to reopen the port, s (wall time)',
                        {'floating_point_range': _float_range(0.01, 600.0)}),
    'diagnostics_period_s': (1.0, 'period of /diagnostics, s (wall time)',
                             {'floating_point_range': _float_range(0.05, 60.0)}),
    'autostart': (False, 'configure and activate at start-up (run as a plain process)', {}),
}


class AccelDriver(LifecycleNode):
    """Lifecycle driver of the accelerometer-block electronics."""

    def __init__(self, node_name: str = 'accel_driver', **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        for name, (default, description, extra) in PARAMETERS.items():
            self.declare_parameter(name, default, ParameterDescriptor(
                description=description, read_only=True, **extra))
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._lock = threading.Lock()  # decoder, accumulator and counters
        self._pub_lock = threading.Lock()  # publishing vs. lifecycle transitions
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._port: serial.SerialBase | None = None
        self._active = False
        self._configured = False
        self._params: dict = {}
        self._period_s = 0.0
        self._scale = 0.0
        self._link_state = 'unconfigured'
        self._link_error = ''
        self._connects = 0
        self._link_losses = 0
        self._windows_published = 0
        self._windows_dropped_clock = 0
        self._internal_errors = 0
        self._raw_published = 0
        self._last_stamp_ns = 0
        self._reported: dict[str, int] = {}
        self._decoder = FrameDecoder()
        self._acc: WindowAccumulator | None = None
        self._last_window: Window | None = None
        self._sf_pub = None
        self._raw_pub = None
        self._diag_previous: dict[str, int] = {}
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self._diag_timer = self.create_timer(
            self.get_parameter('diagnostics_period_s').value, self._publish_diagnostics,
            clock=self._steady)
        self._autostart_timer = None
        self._autostart_backoff: Backoff | None = None
        if self.get_parameter('autostart').value:
            self._autostart_backoff = Backoff(self.get_parameter('reconnect_initial_s').value,
                                              self.get_parameter('reconnect_max_s').value)
            self._autostart_timer = self.create_timer(0.0, self._autostart_step,
                                                      clock=self._steady)

    # --- lifecycle ---------------------------------------------------------------------

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._configure()
        except (ValueError, serial.SerialException, OSError) as exc:
            self.get_logger().error(f'configure failed: {exc}')
            self._close_port()
            self._link_state = 'closed'
            self._link_error = f'configure failed: {exc}'
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def _configure(self) -> None:
        p = {name: self.get_parameter(name).value for name in PARAMETERS}
        n_samples = round(p['window_s'] * p['sample_rate_hz'])
        if n_samples < 2:
            raise ValueError(f'window_s * sample_rate_hz = {p["window_s"]} * '
                             f'{p["sample_rate_hz"]} gives {n_samples} frames; need at least 2')
        if p['reconnect_max_s'] < p['reconnect_initial_s']:
            raise ValueError(f'reconnect_max_s={p["reconnect_max_s"]} is below '
                             f'reconnect_initial_s={p["reconnect_initial_s"]}')
        self._params = p
        self._period_s = 1.0 / p['sample_rate_hz']
        self._scale = check_scale(p['scale_mps2_per_lsb'])
        self._acc = WindowAccumulator(n_samples, self._scale, p['reject_status_mask'],
                                      p['covariance_method'], p['n_batches'])
        self._decoder = FrameDecoder()
        self._reported = {}
        self._link_losses = self._windows_published = self._raw_published = 0
        self._windows_dropped_clock = self._internal_errors = self._last_stamp_ns = 0
        self._port = self._open()
        self._connects = 1
        self._link_state = 'connected'
        self._link_error = ''
        self.get_logger().info(
            f'opened {p["port"]}: {PROTOCOL_NAME}, {p["sample_rate_hz"]:g} Hz, window '
            f'{n_samples} frames, covariance {p["covariance_method"]}')
        self._sf_pub = self.create_lifecycle_publisher(Imu, SPECIFIC_FORCE_TOPIC,
                                                       SPECIFIC_FORCE_QOS)
        if p['publish_raw']:
            self._raw_pub = self.create_lifecycle_publisher(Vector3Stamped, RAW_TOPIC,
                                                            qos_profile_sensor_data)
        self._stop.clear()
        self._thread = threading.Thread(target=self._reader, name='accel_reader', daemon=True)
        self._thread.start()
        self._configured = True

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        with self._pub_lock:
            result = super().on_activate(state)
            with self._lock:
                if self._acc is not None:
                    self._acc.abandon()
                self._active = result == TransitionCallbackReturn.SUCCESS
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        with self._pub_lock:
            with self._lock:
                self._active = False
            return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.close()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.close()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.close()
        return TransitionCallbackReturn.SUCCESS

    def close(self) -> None:
        """Stop the reader thread, close the port and remove the publishers."""
        with self._pub_lock, self._lock:
            self._active = False
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._close_port()
        self._configured = False
        self._link_state = 'unconfigured'
        for pub in (self._sf_pub, self._raw_pub):
            if pub is not None:
                self.destroy_lifecycle_publisher(pub)
        self._sf_pub = self._raw_pub = None

    def _autostart_step(self) -> None:
        assert self._autostart_timer is not None and self._autostart_backoff is not None
        self.destroy_timer(self._autostart_timer)
        self._autostart_timer = None
        if not self._configured:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                delay = self._autostart_backoff.next_delay()
                self.get_logger().warn(f'autostart: configure failed, retrying in {delay:g} s')
                self._autostart_timer = self.create_timer(delay, self._autostart_step,
                                                          clock=self._steady)
                return
        if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            self.get_logger().error('autostart: activate failed')

    # --- link --------------------------------------------------------------------------

    def _open(self) -> serial.SerialBase:
        p = self._params
        port = serial.serial_for_url(p['port'], baudrate=p['baud_rate'], timeout=READ_TIMEOUT_S)
        if hasattr(port, 'reset_input_buffer'):
            port.reset_input_buffer()
        return port

    def _close_port(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except (serial.SerialException, OSError):
                pass

    def _reader(self) -> None:
        """Read everything available, reopen a lost port with backoff (reader thread)."""
        p = self._params
        backoff = Backoff(p['reconnect_initial_s'], p['reconnect_max_s'])
        while not self._stop.is_set():
            if self._port is None:
                try:
                    self._port = self._open()
                except (serial.SerialException, OSError, ValueError) as exc:
                    delay = backoff.next_delay()
                    self._link_error = str(exc)
                    self.get_logger().warn(f'cannot reopen {p["port"]}: {exc}; retrying',
                                           throttle_duration_sec=5.0)
                    self._stop.wait(delay)
                    continue
                tries = backoff.attempts + 1
                backoff.reset()
                with self._lock:
                    self._connects += 1
                    self._link_state = 'connected'
                    self._link_error = ''
                self.get_logger().info(f'reopened {p["port"]} (attempt {tries})')
            try:
                waiting = self._port.in_waiting
                data = self._port.read(waiting if waiting > 0 else 1)
            except (serial.SerialException, OSError, TypeError) as exc:
                # TypeError: pyserial's posix read on a port closed under it
                self._lose_link(exc)
                continue
            if data:
                try:
                    self._handle(data, self.get_clock().now())
                except Exception as exc:  # a bug must not kill the reader: count, log, go on
                    with self._lock:
                        self._internal_errors += 1
                    self.get_logger().error(f'handling {len(data)} bytes failed: {exc!r}',
                                            throttle_duration_sec=5.0)

    def _lose_link(self, exc: Exception) -> None:
        self._close_port()
        with self._lock:
            self._link_losses += 1
            self._link_state = 'reconnecting'
            self._link_error = str(exc)
            self._decoder.reset_sequence()
            if self._acc is not None:
                self._acc.abandon()
        self.get_logger().warn(f'lost {self._params["port"]}: {exc}; reconnecting',
                               throttle_duration_sec=5.0)

    # --- data path ---------------------------------------------------------------------

    def _handle(self, data: bytes, now: Time) -> None:
        windows: list[tuple[int, Window]] = []
        with self._lock:
            received = self._decoder.feed(data)
            active = self._active
            if active and self._acc is not None:
                for k, r in enumerate(received):
                    window = self._acc.add(r)
                    if window is not None:
                        windows.append((k, window))
        if not received:
            return
        with self._pub_lock:
            if self._active:
                self._publish(received, windows, now.nanoseconds)
        self._warn_on_new_rejections()

    def _publish(self, received: list[Received], windows: list[tuple[int, Window]],
                 now_ns: int) -> None:
        if now_ns == 0 and (windows or self._raw_pub is not None):
            # use_sim_time before the first /clock: such stamps would mean nothing
            with self._lock:
                self._windows_dropped_clock += len(windows)
            self.get_logger().warn('no clock yet (use_sim_time without /clock): windows '
                                   'dropped', throttle_duration_sec=5.0)
            return
        last = len(received) - 1
        for k, window in windows:
            self._publish_window(window, self._frame_stamp(now_ns, last - k))
        if self._raw_pub is not None:
            self._publish_raw(received, now_ns)

    def _frame_stamp(self, now_ns: int, frames_after: int) -> Time:
        """Back-date a frame of a chunk by the frames read after it, keeping stamps monotonic."""
        ns = now_ns - round(frames_after * self._period_s * 1e9)
        ns = max(ns, self._last_stamp_ns, 0)
        self._last_stamp_ns = ns
        return Time(nanoseconds=ns, clock_type=self.get_clock().clock_type)

    def _publish_window(self, window: Window, stamp: Time) -> None:
        msg = Imu()
        msg.header.stamp = stamp.to_msg()
        msg.header.frame_id = self._params['frame_id']
        msg.orientation_covariance[0] = -1.0
        msg.angular_velocity_covariance[0] = -1.0
        x, y, z = (float(v) for v in window.mean_mps2)
        msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = x, y, z
        msg.linear_acceleration_covariance = [float(v) for v in window.cov_mps2.ravel()]
        assert self._sf_pub is not None
        self._sf_pub.publish(msg)
        with self._lock:
            self._windows_published += 1
            self._last_window = window

    def _publish_raw(self, received: list[Received], now_ns: int) -> None:
        assert self._raw_pub is not None
        last = len(received) - 1
        frame_id = self._params['frame_id']
        scale = self._scale
        for k, r in enumerate(received):
            msg = Vector3Stamped()
            ns = max(0, now_ns - round((last - k) * self._period_s * 1e9))
            stamp = Time(nanoseconds=ns, clock_type=self.get_clock().clock_type)
            msg.header.stamp = stamp.to_msg()
            msg.header.frame_id = frame_id
            cx, cy, cz = r.frame.counts
            msg.vector.x, msg.vector.y, msg.vector.z = cx * scale, cy * scale, cz * scale
            self._raw_pub.publish(msg)
            self._raw_published += 1

    def _counters(self) -> dict[str, int]:
        s = self._decoder.stats
        counters = {
            'frames_ok': s.frames_ok,
            'frames_dropped': s.frames_dropped,
            'frames_corrupt': s.frames_corrupt,
            'frames_malformed': s.frames_malformed,
            'seq_gaps': s.seq_gaps,
            'seq_jumps': s.seq_jumps,
            'resyncs': s.resyncs,
            'bytes_received': s.bytes_received,
            'bytes_discarded': s.bytes_discarded,
            'windows_published': self._windows_published,
            'windows_dropped_clock': self._windows_dropped_clock,
            'internal_errors': self._internal_errors,
            'raw_published': self._raw_published,
            'connects': self._connects,
            'link_losses': self._link_losses,
        }
        a = self._acc.stats if self._acc is not None else WindowStats()
        counters['windows_dropped_gap'] = a.windows_dropped_gap
        counters['windows_dropped_status'] = a.windows_dropped_status
        for name, count in a.status_bits.items():
            counters[f'status_{name}'] = count
        return counters

    def _warn_on_new_rejections(self) -> None:
        with self._lock:
            counters = self._counters()
        watched = ('frames_dropped', 'frames_corrupt', 'frames_malformed', 'seq_jumps',
                   'windows_dropped_gap', 'windows_dropped_status', 'internal_errors')
        new = {k: counters[k] - self._reported.get(k, 0) for k in watched
               if counters[k] != self._reported.get(k, 0)}
        if new:
            self._reported.update({k: counters[k] for k in new})
            text = ', '.join(f'{k} +{v}' for k, v in new.items())
            self.get_logger().warn(f'rejected data: {text} (totals on {DIAGNOSTICS_TOPIC})',
                                   throttle_duration_sec=2.0)

    def _publish_diagnostics(self) -> None:
        with self._lock:
            counters = self._counters()
            link = self._link_state
            error = self._link_error
            active = self._active
            window = self._last_window
        status = DiagnosticStatus()
        status.name = f'{self.get_name()}: accelerometer block link'
        status.hardware_id = str(self.get_parameter('port').value)
        previous = self._diag_previous
        self._diag_previous = counters
        bad = [k for k in ('frames_dropped', 'frames_corrupt', 'frames_malformed', 'seq_jumps',
                           'windows_dropped_gap', 'windows_dropped_status',
                           'windows_dropped_clock', 'internal_errors')
               if counters.get(k, 0) > previous.get(k, 0)]
        if link == 'unconfigured':
            status.level = DiagnosticStatus.WARN
            status.message = 'unconfigured: port closed, nothing published'
        elif link != 'connected':
            status.level = DiagnosticStatus.ERROR
            status.message = f'link {link}: {error}'
        elif counters['frames_ok'] == previous.get('frames_ok', 0):
            status.level = DiagnosticStatus.WARN
            status.message = 'no frames received'
        elif bad:
            status.level = DiagnosticStatus.WARN
            status.message = 'rejected data: ' + ', '.join(bad)
        else:
            status.level = DiagnosticStatus.OK
            status.message = 'streaming' if active else 'streaming (inactive, not publishing)'
        values = {'link_state': link, 'protocol': PROTOCOL_NAME, 'active': str(active).lower(),
                  'sample_rate_hz': f'{self.get_parameter("sample_rate_hz").value:g}',
                  'window_frames': str(self._acc.n_samples if self._acc else 0)}
        values.update({k: str(v) for k, v in counters.items()})
        if window is not None:
            values['last_window_seq'] = f'{window.first_seq}..{window.last_seq}'
            values['last_window_temperature_c'] = f'{window.temperature_c:.2f}'
            values['last_window_mean_mps2'] = ' '.join(f'{v:.7f}' for v in window.mean_mps2)
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [status]
        self._diag_pub.publish(msg)


class StopRequest:
    """
    SIGINT and SIGTERM handler that only records the request; the spin loop then ends.

    The handlers ``rclpy.init`` installs shut the context down from another thread while the
    reader thread still publishes ('publisher's context is invalid') and raise KeyboardInterrupt
    anywhere in the main thread. Here the reader thread is stopped before the node and the
    context go.
    """

    def __init__(self) -> None:
        self.signum = 0

    def install(self) -> None:
        """Handle SIGINT and SIGTERM from now on."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handler)

    def _handler(self, signum: int, frame: object) -> None:
        self.signum = signum


def main(args: list[str] | None = None) -> None:
    """Run the accelerometer driver until SIGINT or SIGTERM."""
    stop = StopRequest()
    stop.install()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = AccelDriver()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        # The handler runs between Python bytecodes, so the wait must return now and then.
        while not stop.signum:
            executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
