"""Lifecycle node of the accelerometer block: frames in, averaged specific force out.

A reader thread reads everything the port has (pyserial ``serial_for_url``: real ports,
``socket://``, ptys), decodes it with the stream decoder of the ``protocol`` dialect
(:mod:`bacal_accel.codec`; default ``bacal-frame/1``), cuts the frames into windows with
:class:`bacal_accel.averaging.WindowAccumulator` and publishes each clean window on
``/bacal/accel/specific_force`` (``sensor_msgs/Imu``, contract docs/interface.md §1). Windows
with a sequence gap or a rejected status bit are dropped and counted on ``/diagnostics``, never
published. A window is stamped with the node time its last frame was measured: its device tick
mapped through the lowest-latency read (:mod:`bacal_accel.stamping`), not the time the driver
read it, which a buffer can delay by seconds; ``read_latency_s`` on ``/diagnostics`` says how
far behind the device the reading is.

configure
    read the parameters, pick the dialect, open the port and start the reader thread (the link
    statistics are live from here on). A port that cannot be opened is a link failure, retried
    with backoff (``bacal_ros.link``), not a configure failure; bad parameters fail the
    transition. A port lost later is reopened the same way.
activate
    start windowing and publishing.
deactivate
    stop them (frames are still decoded and counted).
cleanup / shutdown / error
    stop the reader thread and close the port.

With ``autostart`` the node configures and activates itself at start (``bacal_ros.main``), so
it runs as a plain process; otherwise a lifecycle manager drives it. ``/diagnostics`` is
published from start-up on, every ``diagnostics_period_s`` of wall time; reconnect attempts run
on wall time too.
"""

import sys
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecyclePublisher, LifecycleState, TransitionCallbackReturn
from rclpy.qos import qos_profile_sensor_data
from rclpy.time import Time
from sensor_msgs.msg import Imu
import serial

from bacal_accel.averaging import (COVARIANCE_METHODS, DEFAULT_REJECT_MASK, Window,
                                   WindowAccumulator, WindowStats)
from bacal_accel.codec import (AccelCodec, check_scale, DecoderStats, dialect_names, get_dialect,
                               Received, StreamDecoder)
from bacal_accel.stamping import DeviceClock
from bacal_core.run import topics
from bacal_core.spec import ParameterSpec
from bacal_ros import diagnostics, params, qos
from bacal_ros.driver import DriverNode
from bacal_ros.link import LinkMonitor, PORT
from bacal_ros.main import autostart, run_node

READ_TIMEOUT_S = 0.05
THROTTLE_S = 5.0

#: Every parameter is read-only: the link and the windows are set up in configure (change
#: them with cleanup + configure).
PARAMETERS = (
    ParameterSpec('port', 'string', '/dev/ttyUSB1', 'serial port or pyserial URL of the block '
                  'electronics (socket://host:port, a pty path)'),
    ParameterSpec('baud_rate', 'integer', 921600, 'baud rate of the serial line, bit/s (ignored '
                  'by ptys and sockets)', 'bit/s', 1200, 20_000_000),
    ParameterSpec('protocol', 'string', 'bacal-frame/1', 'dialect of the block electronics '
                  f'(known: {", ".join(dialect_names())})'),
    ParameterSpec('sample_rate_hz', 'double', 100.0, 'frame rate of the device in device time, '
                  'Hz', 'Hz', 1.0, 100000.0),
    ParameterSpec('window_s', 'double', 1.0, 'averaging window in device time, s '
                  '(window_s * sample_rate_hz frames, at least 2)', 's', 0.001, 3600.0),
    ParameterSpec('scale_mps2_per_lsb', 'double', 1e-7, 'nominal scale of the channel outputs, '
                  'm/s^2 per LSB', 'm/s^2/LSB', 1e-12, 1.0),
    ParameterSpec('frame_id', 'string', 'accel_block', 'header.frame_id of the published '
                  'messages: the block frame'),
    ParameterSpec('covariance_method', 'string', 'batch_means', 'covariance of the window mean: '
                  'batch_means (consistent for correlated noise) or white (sample covariance / '
                  'n)', choices=COVARIANCE_METHODS),
    ParameterSpec('n_batches', 'integer', 10, 'batches per window for covariance_method '
                  'batch_means (at most the frames per window)', '', 2, 1000),
    ParameterSpec('reject_status_mask', 'integer', DEFAULT_REJECT_MASK, 'status bits that keep a '
                  'window from being published (bit 0-2 over-range x/y/z, 3 temperature not '
                  'settled, 7 self-test fault)', '', 0, 255),
    ParameterSpec('publish_raw', 'bool', False, 'also publish every frame on /bacal/accel/raw '
                  '(m/s^2)'),
    ParameterSpec('reconnect_min_s', 'double', 0.2, 'first delay before reopening a port that '
                  'could not be opened or was lost, s (wall time); doubles per failed attempt',
                  's', 0.01, 60.0),
    ParameterSpec('reconnect_max_s', 'double', 5.0, 'cap of the doubling reconnect delay, s '
                  '(wall time); at least reconnect_min_s', 's', 0.01, 600.0),
    ParameterSpec('silence_timeout_s', 'double', 1.0, 'no byte for this long on an open port '
                  'means the block is silent (hung, or switched off): logged, counted and shown '
                  'as silent (ERROR) on /diagnostics until bytes come again, s (wall time)',
                  's', 0.05, 600.0),
    ParameterSpec('clock_tolerance_ppm', 'double', 200.0, 'bound of the rate error of the '
                  "device tick against the node clock, ppm: how fast the stamps' offset may "
                  'grow between low-latency reads', 'ppm', 1.0, 10000.0),
    ParameterSpec('diagnostics_period_s', 'double', 1.0, 'period of /diagnostics, s (wall time)',
                  's', 0.05, 60.0),
    ParameterSpec('autostart', 'bool', False, 'configure and activate at start, for running '
                  'without a lifecycle manager (tests, demo); false: wait for '
                  '/accel_driver/change_state'),
)


class AccelNode(DriverNode):
    """Lifecycle driver of the accelerometer-block electronics."""

    def __init__(self, node_name: str = 'accel_driver', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.params = params.declare(self, PARAMETERS)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._lock = threading.Lock()  # decoder, accumulator, link monitor and counters
        self._pub_lock = threading.Lock()  # publishing vs. lifecycle transitions
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._port: serial.SerialBase | None = None
        self._active = False
        self._configured = False
        self._scale = 0.0
        self._codec: AccelCodec | None = None
        self._decoder: StreamDecoder | None = None
        self._link: LinkMonitor | None = None
        self._windows_published = 0
        self._windows_dropped_clock = 0
        self._internal_errors = 0
        self._raw_published = 0
        self._last_stamp_ns = 0
        self._device_clock: DeviceClock | None = None
        self._last_rx_s = 0.0
        self._silent_since_s: float | None = None
        self._silences = 0
        self._reported: dict[str, int] = {}
        self._acc: WindowAccumulator | None = None
        self._last_window: Window | None = None
        self._sf_pub: LifecyclePublisher | None = None
        self._raw_pub: LifecyclePublisher | None = None
        self._diag_previous: dict[str, int] = {}
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                               qos.DIAGNOSTICS)
        self._diag_timer = self.create_timer(self.params['diagnostics_period_s'],
                                             self._publish_diagnostics, clock=self._steady)

    # --- lifecycle ---------------------------------------------------------------------

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        p = self.params
        try:
            n_samples = round(p['window_s'] * p['sample_rate_hz'])
            if n_samples < 2:
                raise ValueError(f'window_s * sample_rate_hz = {p["window_s"]} * '
                                 f'{p["sample_rate_hz"]} gives {n_samples} frames; need at '
                                 f'least 2')
            codec = get_dialect(p['protocol'])
            link = LinkMonitor(p['reconnect_min_s'], p['reconnect_max_s'])
            self._scale = check_scale(p['scale_mps2_per_lsb'])
            acc = WindowAccumulator(n_samples, self._scale, p['reject_status_mask'],
                                    p['covariance_method'], p['n_batches'])
            clock = DeviceClock(p['clock_tolerance_ppm'], codec.tick_modulo_us)
        except ValueError as exc:
            self.get_logger().error(f'configure failed: {exc}')
            return TransitionCallbackReturn.FAILURE
        with self._lock:
            self._codec, self._decoder, self._link, self._acc = codec, codec.decoder(), link, acc
            self._device_clock = clock
            self._reported = {}
            self._windows_published = self._raw_published = 0
            self._windows_dropped_clock = self._internal_errors = self._last_stamp_ns = 0
            self._silences = 0
            self._silent_since_s = None
        self.get_logger().info(
            f'configured {p["port"]}: {codec.name}, {p["sample_rate_hz"]:g} Hz, window '
            f'{n_samples} frames, covariance {p["covariance_method"]}')
        # depth 100, as docs/interface.md states (bacal_ros.qos.EVENTS is that profile)
        self._sf_pub = self.create_lifecycle_publisher(Imu, topics.SPECIFIC_FORCE, qos.EVENTS)
        if p['publish_raw']:
            self._raw_pub = self.create_lifecycle_publisher(Vector3Stamped, topics.ACCEL_RAW,
                                                            qos_profile_sensor_data)
        self._connect()
        self._stop.clear()
        self._thread = threading.Thread(target=self._reader, name='accel_reader', daemon=True)
        self._thread.start()
        self._configured = True
        return TransitionCallbackReturn.SUCCESS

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

    def release(self) -> None:
        """Stop the reader thread, close the port and remove the publishers."""
        with self._pub_lock, self._lock:
            self._active = False
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._close_port()
        self._configured = False
        for pub in (self._sf_pub, self._raw_pub):
            if pub is not None:
                self.destroy_lifecycle_publisher(pub)
        self._sf_pub = self._raw_pub = None

    # --- link --------------------------------------------------------------------------

    def _open(self) -> serial.SerialBase:
        p = self.params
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

    def _connect(self) -> None:
        """Try once to open the port; the link monitor schedules the next try if it fails."""
        assert self._link is not None
        name = self.params['port']
        try:
            port = self._open()
        except (serial.SerialException, OSError, ValueError) as exc:
            with self._lock:
                delay = self._link.open_failed(f'{name}: {exc}', time.monotonic())
                attempts = self._link.open_failures
            self.get_logger().warn(f'cannot open {name}: {exc}; retrying in {delay:g} s '
                                   f'(attempt {attempts})', throttle_duration_sec=THROTTLE_S)
            return
        with self._lock:
            self._port = port
            self._link.connected()
            if self._device_clock is not None:
                self._device_clock.reset()  # another link: its reads say nothing of the old one's
            again = self._link.reconnects
            self._last_rx_s = time.monotonic()
            self._silent_since_s = None
        self.get_logger().info(f'reopened {name} (reconnect {again})' if again
                               else f'opened {name}')

    def _reader(self) -> None:
        """Read everything available, reopen a lost port with backoff (reader thread)."""
        link = self._link
        assert link is not None
        while not self._stop.is_set():
            if self._port is None:
                with self._lock:
                    wait = link.wait_s(time.monotonic())
                if wait > 0.0:
                    self._stop.wait(wait)
                else:
                    self._connect()
                continue
            try:
                waiting = self._port.in_waiting
                data = self._port.read(waiting if waiting > 0 else 1)
            except (serial.SerialException, OSError, TypeError) as exc:
                # TypeError: pyserial's posix read on a port closed under it
                self._lose_link(exc)
                continue
            self._watch_silence(bool(data))
            if data:
                try:
                    self._handle(data, self.get_clock().now())
                except Exception as exc:  # a bug must not kill the reader: count, log, go on
                    with self._lock:
                        self._internal_errors += 1
                    self.get_logger().error(f'handling {len(data)} bytes failed: {exc!r}',
                                            throttle_duration_sec=THROTTLE_S)

    def _watch_silence(self, received: bool) -> None:
        """Report a block that sends nothing on an open port, and its return (reader thread)."""
        now = time.monotonic()
        silent_since = self._silent_since_s
        if received:
            quiet, self._last_rx_s = now - self._last_rx_s, now
            if silent_since is not None:
                with self._lock:
                    self._silent_since_s = None
                self.get_logger().info(f'{self.params["port"]}: bytes again after {quiet:.1f} s '
                                       f'of silence')
            return
        quiet = now - self._last_rx_s
        if silent_since is None and quiet > self.params['silence_timeout_s']:
            with self._lock:
                self._silent_since_s = now
                self._silences += 1
                count = self._silences
            self.get_logger().warn(f'{self.params["port"]}: no byte for {quiet:.1f} s with the '
                                   f'port open: the block is silent (hung or switched off); '
                                   f'silence {count}')

    def _lose_link(self, exc: Exception) -> None:
        self._close_port()
        with self._lock:
            assert self._link is not None and self._decoder is not None
            self._link.failed(PORT, str(exc), time.monotonic())
            wait = self._link.wait_s(time.monotonic())
            self._decoder.reset_sequence()
            if self._acc is not None:
                self._acc.abandon()
        self.get_logger().warn(f'lost {self.params["port"]}: {exc}; reconnecting in '
                               f'{wait:.2g} s', throttle_duration_sec=THROTTLE_S)

    def _link_state(self) -> str:
        """Return the link state shown on /diagnostics (caller holds the lock)."""
        link = self._link
        if not self._configured or link is None:
            return 'unconfigured'
        if link.up:
            return 'connected'
        return 'reconnecting' if link.connects else 'connecting'

    # --- data path ---------------------------------------------------------------------

    def _handle(self, data: bytes, now: Time) -> None:
        windows: list[Window] = []
        with self._lock:
            assert self._decoder is not None
            received = self._decoder.feed(data)
            active = self._active
            if active and self._acc is not None:
                for r in received:
                    window = self._acc.add(r)
                    if window is not None:
                        windows.append(window)
        if not received:
            return
        with self._pub_lock:
            if self._active:
                self._publish(received, windows, now.nanoseconds)
        self._warn_on_new_rejections()

    def _publish(self, received: list[Received], windows: list[Window],
                 now_ns: int) -> None:
        if now_ns == 0:
            # use_sim_time before the first /clock: such stamps (and reads) would mean nothing
            if windows or self._raw_pub is not None:
                with self._lock:
                    self._windows_dropped_clock += len(windows)
                self.get_logger().warn('no clock yet (use_sim_time without /clock): windows '
                                       'dropped', throttle_duration_sec=5.0)
            return
        clock = self._device_clock
        assert clock is not None
        clock.observe(received[-1].frame.tick_us, now_ns)
        for window in windows:
            self._publish_window(window, self._window_stamp(clock.stamp_ns(window.last_tick_us)))
        if self._raw_pub is not None:
            self._publish_raw(received, clock)

    def _window_stamp(self, ns: int) -> Time:
        """Return the stamp of a window measured at ``ns``, keeping the stamps monotonic."""
        ns = max(ns, self._last_stamp_ns, 0)
        self._last_stamp_ns = ns
        return Time(nanoseconds=ns, clock_type=self.get_clock().clock_type)

    def _publish_window(self, window: Window, stamp: Time) -> None:
        msg = Imu()
        msg.header.stamp = stamp.to_msg()
        msg.header.frame_id = self.params['frame_id']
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

    def _publish_raw(self, received: list[Received], clock: DeviceClock) -> None:
        assert self._raw_pub is not None
        frame_id = self.params['frame_id']
        scale = self._scale
        for r in received:
            msg = Vector3Stamped()
            ns = max(0, clock.stamp_ns(r.frame.tick_us))
            stamp = Time(nanoseconds=ns, clock_type=self.get_clock().clock_type)
            msg.header.stamp = stamp.to_msg()
            msg.header.frame_id = frame_id
            cx, cy, cz = r.frame.counts
            msg.vector.x, msg.vector.y, msg.vector.z = cx * scale, cy * scale, cz * scale
            self._raw_pub.publish(msg)
            self._raw_published += 1

    def _counters(self) -> dict[str, int]:
        s = self._decoder.stats if self._decoder is not None else DecoderStats()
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
            'connects': self._link.connects if self._link is not None else 0,
            'link_losses': self._link.drops if self._link is not None else 0,
            'open_failures': self._link.open_failures if self._link is not None else 0,
            'silences': self._silences,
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
            self.get_logger().warn(f'rejected data: {text} (totals on {topics.DIAGNOSTICS})',
                                   throttle_duration_sec=2.0)

    def _publish_diagnostics(self) -> None:
        with self._lock:
            counters = self._counters()
            link = self._link_state()
            error = self._link.last_error if self._link is not None else ''
            active = self._active
            window = self._last_window
            silent_since = self._silent_since_s
            clock = self._device_clock
        previous = self._diag_previous
        self._diag_previous = counters
        bad = [k for k in ('frames_dropped', 'frames_corrupt', 'frames_malformed', 'seq_jumps',
                           'windows_dropped_gap', 'windows_dropped_status',
                           'windows_dropped_clock', 'internal_errors')
               if counters.get(k, 0) > previous.get(k, 0)]
        if link == 'unconfigured':
            level, message = diagnostics.WARN, 'unconfigured: port closed, nothing published'
        elif link != 'connected':
            level, message = diagnostics.ERROR, f'link {link}: {error}'
        elif silent_since is not None:
            level, message = diagnostics.ERROR, ('block silent: the port is open but no byte '
                                                 'came for more than silence_timeout_s')
        elif counters['frames_ok'] == previous.get('frames_ok', 0):
            level, message = diagnostics.WARN, 'no frames received'
        elif bad:
            level, message = diagnostics.WARN, 'rejected data: ' + ', '.join(bad)
        else:
            level = diagnostics.OK
            message = 'streaming' if active else 'streaming (inactive, not publishing)'
        values: dict[str, object] = {
            'link_state': link, 'silent': silent_since is not None,
            'protocol': self.params['protocol'], 'active': active,
            'sample_rate_hz': f'{self.params["sample_rate_hz"]:g}',
            'window_frames': self._acc.n_samples if self._acc else 0,
            'read_latency_s': (f'{clock.latency_ns * 1e-9:.3f}'
                               if clock is not None and clock.started else ''),
            **counters}
        if window is not None:
            values['last_window_seq'] = f'{window.first_seq}..{window.last_seq}'
            values['last_window_temperature_c'] = f'{window.temperature_c:.2f}'
            values['last_window_mean_mps2'] = ' '.join(f'{v:.7f}' for v in window.mean_mps2)
        self._diag_pub.publish(diagnostics.array(self, diagnostics.status(
            f'{self.get_name()}: accelerometer block link', level, message, values,
            hardware_id=str(self.params['port']))))


def _start(node: AccelNode) -> bool:
    return not node.params['autostart'] or autostart(node)


def main(args: list[str] | None = None) -> int:
    """Run the driver until SIGINT or SIGTERM; with ``autostart`` configure and activate first."""
    return run_node('accel_driver', AccelNode, args, start=_start, close=AccelNode.release)


if __name__ == '__main__':
    sys.exit(main())
