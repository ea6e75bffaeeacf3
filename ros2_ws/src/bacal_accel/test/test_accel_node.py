"""The installed accel_driver (``bacal_accel.accel_node``) as a process, fed over a pty."""

import os
from pathlib import Path
import signal
import sys
import threading
import time
import tty

from lifecycle_msgs.msg import Transition
import numpy as np
import pytest
from rosgraph_msgs.msg import Clock

from bacal_accel.codec import Frame, Status
from bacal_accel.frame1 import counts_from_mps2, encode_frame

sys.path.insert(0, str(Path(__file__).resolve().parent))
from accel_listener import Listener  # noqa: E402, I100

pytestmark = pytest.mark.ros

SCALE = 1e-7
RATE_HZ = 200.0
WINDOW_S = 0.5
N_WINDOW = int(RATE_HZ * WINDOW_S)
TRUTH = np.array([0.12, -0.34, 9.80665])
NOISE = 2e-3


class Pty:
    """A pseudo-terminal reached through a symlink, so a test can replace the port under it."""

    def __init__(self, link: Path) -> None:
        self.link = link
        self.master = -1
        self.slave = -1
        self.make()

    def make(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        tmp = self.link.with_suffix('.new')
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(os.ttyname(self.slave))
        os.replace(tmp, self.link)

    def close(self) -> None:
        for fd in (self.slave, self.master):
            if fd >= 0:
                os.close(fd)
        self.master = self.slave = -1

    def send(self, chunks: list[bytes], rate_hz: float) -> None:
        """Write one chunk per frame period, paced on the monotonic clock."""
        t0 = time.monotonic()
        for i, chunk in enumerate(chunks):
            delay = t0 + i / rate_hz - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if chunk:
                os.write(self.master, chunk)


def noisy_frames(rng, first_seq, n, offset=None):
    frames = []
    for i in range(n):
        y = TRUTH + rng.normal(0.0, NOISE, 3)
        if offset is not None and i in offset:
            y = y + offset[i]
        counts = tuple(counts_from_mps2(v, SCALE) for v in y)
        seq = (first_seq + i) % 65536
        frames.append(Frame(seq=seq, tick_us=seq * 5000, counts=counts, temperature_c=25.0))
    return frames


@pytest.fixture
def listener(ros_domain_id, monkeypatch):
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    ear = Listener(ros_domain_id)
    yield ear
    ear.close()


def start_driver(processes, executable, port: Path, *extra: str, autostart: bool = True):
    return processes.start('driver', [
        str(executable('bacal_accel', 'accel_driver')), '--ros-args',
        '-p', f'port:={port}', '-p', f'autostart:={str(autostart).lower()}',
        '-p', f'sample_rate_hz:={RATE_HZ}',
        '-p', f'window_s:={WINDOW_S}', '-p', 'covariance_method:=white',
        '-p', 'diagnostics_period_s:=0.2', '-p', 'frame_id:=block_test',
        '-p', 'reconnect_min_s:=0.05', '-p', 'reconnect_max_s:=0.2', *extra])


def test_driver_publishes_clean_windows_and_counts_rejections(
        processes, executable, wait_for, listener, tmp_path):
    pty = Pty(tmp_path / 'accel')
    try:
        start_driver(processes, executable, pty.link)
        wait_for(lambda: listener.diagnostics().get('link_state') == 'connected', 30,
                 what='the driver to open the port')
        rng = np.random.default_rng(4)
        n = 800
        # frames 250 (corrupt) and 550 (self-test fault) carry a 0.5 m/s^2 offset, 25 sigma of
        # a window mean: a window that contained one would fail the z-test below
        frames = noisy_frames(rng, 65300, n, offset={250: 0.5, 550: 0.5})
        frames[550] = Frame(frames[550].seq, frames[550].tick_us, frames[550].counts,
                            status=int(Status.SELF_TEST_FAULT), temperature_c=25.0)
        chunks = [encode_frame(f) for f in frames]
        corrupt = bytearray(chunks[250])
        corrupt[9] ^= 0x10
        chunks[250] = bytes(corrupt)
        chunks[400] = b''
        chunks[100] = b'\x00garbage\xa5' + chunks[100]
        pty.send(chunks, 2 * RATE_HZ)

        def settled():
            d = listener.diagnostics()
            return d if d.get('frames_ok') == str(n - 2) else None

        d = wait_for(settled, 20, what='all frames to be counted on /diagnostics')
        assert d['frames_corrupt'] == '1'
        assert d['frames_dropped'] == '2'
        assert d['seq_gaps'] == '2'
        assert d['frames_malformed'] == '0'
        assert d['bytes_discarded'] == str(9 + 25)
        assert d['resyncs'] == '2'
        assert d['status_self_test_fault'] == '1'
        assert d['windows_dropped_gap'] == '2'
        assert d['windows_dropped_status'] == '1'
        # windows: [0, 100), [100, 200), [251, 351), [401, 501), [601, 701); 701.. incomplete
        assert d['windows_published'] == '5'
        imu = wait_for(lambda: len(listener.windows()) >= 5 and listener.windows(), 10,
                       what='five windows on the topic')
        assert len(imu) == 5
        z = []
        for msg in imu:
            assert msg.header.frame_id == 'block_test'
            assert msg.orientation_covariance[0] == -1.0
            assert msg.angular_velocity_covariance[0] == -1.0
            acc = msg.linear_acceleration
            mean = np.array([acc.x, acc.y, acc.z])
            cov = np.array(msg.linear_acceleration_covariance).reshape(3, 3)
            np.testing.assert_allclose(cov, cov.T)
            # white estimate from 99 dof (sd 0.14 of the ratio) near NOISE^2 / n
            ratio = np.diag(cov) / (NOISE ** 2 / N_WINDOW)
            assert np.all((ratio > 0.55) & (ratio < 1.6)), ratio
            z.extend((mean - TRUTH) / np.sqrt(np.diag(cov)))
        assert np.max(np.abs(z)) < 4.5, z
        stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in imu]
        assert all(b > a for a, b in zip(stamps, stamps[1:]))
    finally:
        pty.close()


def test_driver_reopens_a_closed_port(processes, executable, wait_for, listener, tmp_path):
    pty = Pty(tmp_path / 'accel')
    try:
        start_driver(processes, executable, pty.link)
        wait_for(lambda: listener.diagnostics().get('link_state') == 'connected', 30,
                 what='the driver to open the port')
        rng = np.random.default_rng(5)
        pty.send([encode_frame(f) for f in noisy_frames(rng, 0, 250)], 4 * RATE_HZ)
        wait_for(lambda: listener.diagnostics().get('windows_published') == '2', 10,
                 what='two windows before the port closes')
        pty.close()
        d = wait_for(lambda: listener.diagnostics().get('link_state') == 'reconnecting'
                     and listener.diagnostics(), 10, what='the driver to notice the lost port')
        assert d['link_losses'] == '1'
        pty.make()
        wait_for(lambda: listener.diagnostics().get('connects') == '2', 10,
                 what='the driver to reopen the port')
        # a new link starts a fresh sequence: no frames counted as dropped across it
        pty.send([encode_frame(f) for f in noisy_frames(rng, 40000, 220)], 4 * RATE_HZ)
        d = wait_for(lambda: listener.diagnostics().get('windows_published') == '4'
                     and listener.diagnostics(), 10, what='two windows after the reconnect')
        assert d['link_state'] == 'connected'
        assert d['frames_dropped'] == '0'
        assert d['windows_dropped_gap'] == '1'
        assert len(listener.windows()) == 4
    finally:
        pty.close()


def test_a_block_that_falls_silent_is_reported_and_its_return_too(
        processes, executable, wait_for, listener, tmp_path):
    # the port stays open and error-free; only the bytes stop (a hung block)
    pty = Pty(tmp_path / 'accel')
    try:
        start_driver(processes, executable, pty.link, '-p', 'silence_timeout_s:=0.5')
        wait_for(lambda: listener.diagnostics().get('active') == 'true', 30,
                 what='the driver to activate')
        rng = np.random.default_rng(7)
        pty.send([encode_frame(f) for f in noisy_frames(rng, 0, 250)], 4 * RATE_HZ)
        d = wait_for(lambda: listener.diagnostics().get('windows_published') == '2'
                     and listener.diagnostics(), 10,
                     what='two windows before the block falls silent')
        assert d['silent'] == 'false'
        before = int(d['silences'])  # 1 if the first frame took longer than 0.5 s to come
        d = wait_for(lambda: listener.diagnostics().get('silent') == 'true'
                     and listener.diagnostics(), 5, what='the silence on /diagnostics')
        assert d['link_state'] == 'connected' and d['silences'] == str(before + 1)
        assert d['link_losses'] == '0'
        # the block ran on meanwhile: its sequence jumps, the window across it is dropped
        pty.send([encode_frame(f) for f in noisy_frames(rng, 1000, 220)], 4 * RATE_HZ)
        d = wait_for(lambda: listener.diagnostics().get('windows_published') == '4'
                     and listener.diagnostics(), 10, what='two windows after the silence')
        assert d['silent'] == 'false' and d['silences'] == str(before + 1)
        assert d['frames_dropped'] == str(1000 - 250) and d['windows_dropped_gap'] == '1'
        log = processes.log('driver')
        assert f'the block is silent (hung or switched off); silence {before + 1}' in log, log
        assert 's of silence' in log, log
    finally:
        pty.close()


def test_driver_stamps_with_the_simulated_clock_and_waits_for_it(processes, executable,
                                                                 wait_for, listener, tmp_path):
    pty = Pty(tmp_path / 'accel')
    try:
        start_driver(processes, executable, pty.link, '-p', 'use_sim_time:=true')
        wait_for(lambda: listener.diagnostics().get('active') == 'true', 30,
                 what='the driver to activate')
        rng = np.random.default_rng(6)
        pty.send([encode_frame(f) for f in noisy_frames(rng, 0, 210)], 4 * RATE_HZ)
        d = wait_for(lambda: listener.diagnostics().get('frames_ok') == '210'
                     and listener.diagnostics(), 10, what='the frames without a clock')
        assert d['windows_dropped_clock'] == '2' and d['windows_published'] == '0'
        sim = Clock()
        sim.clock.sec, sim.clock.nanosec = 5000, 250_000_000
        for _ in range(20):
            listener.clock_pub.publish(sim)
            time.sleep(0.05)
        pty.send([encode_frame(f) for f in noisy_frames(rng, 210, 200)], 4 * RATE_HZ)
        imu = wait_for(lambda: len(listener.windows()) >= 2 and listener.windows(), 10,
                       what='windows stamped with the simulated clock')
        stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in imu]
        # the clock stands still at 5000.25 s; back-dating by frames read later stays < 1 s
        assert all(4999.25 < t <= 5000.25 for t in stamps), stamps
    finally:
        pty.close()


def test_driver_without_its_port_says_so_and_connects_once_it_appears(
        processes, executable, wait_for, listener, tmp_path):
    # a port missing at configure is a link failure retried with backoff, as on the turntable
    link = tmp_path / 'accel'
    start_driver(processes, executable, link)
    d = wait_for(lambda: listener.diagnostics().get('link_state') == 'connecting'
                 and int(listener.diagnostics().get('open_failures', '0')) >= 2
                 and listener.diagnostics(), 30, what='diagnostics of the missing port')
    assert d['active'] == 'true' and d['connects'] == '0'
    pty = Pty(link)
    try:
        wait_for(lambda: listener.diagnostics().get('link_state') == 'connected', 10,
                 what='the driver to open the port once it exists')
        rng = np.random.default_rng(8)
        pty.send([encode_frame(f) for f in noisy_frames(rng, 0, 100)], 4 * RATE_HZ)
        wait_for(lambda: len(listener.windows()) == 1, 10, what='a window')
    finally:
        pty.close()


def test_driver_follows_lifecycle_transitions_of_a_manager(
        processes, executable, wait_for, listener, tmp_path):
    pty = Pty(tmp_path / 'accel')
    rng = np.random.default_rng(9)
    try:
        start_driver(processes, executable, pty.link, autostart=False)
        wait_for(lambda: listener.diagnostics().get('link_state') == 'unconfigured', 30,
                 what='diagnostics of the unconfigured driver')
        assert listener.transition(Transition.TRANSITION_CONFIGURE)
        d = wait_for(lambda: listener.diagnostics().get('link_state') == 'connected'
                     and listener.diagnostics(), 10, what='the port to open on configure')
        assert d['active'] == 'false'
        # inactive: frames are decoded and counted, nothing is published
        pty.send([encode_frame(f) for f in noisy_frames(rng, 0, 150)], 4 * RATE_HZ)
        wait_for(lambda: listener.diagnostics().get('frames_ok') == '150', 10,
                 what='frames counted while inactive')
        assert listener.transition(Transition.TRANSITION_ACTIVATE)
        wait_for(lambda: listener.diagnostics().get('active') == 'true', 10, what='activation')
        pty.send([encode_frame(f) for f in noisy_frames(rng, 150, 100)], 4 * RATE_HZ)
        wait_for(lambda: len(listener.windows()) == 1, 10, what='a window once active')
        assert listener.transition(Transition.TRANSITION_DEACTIVATE)
        pty.send([encode_frame(f) for f in noisy_frames(rng, 250, 100)], 4 * RATE_HZ)
        wait_for(lambda: listener.diagnostics().get('frames_ok') == '350', 10,
                 what='frames counted after deactivation')
        assert len(listener.windows()) == 1
        assert listener.transition(Transition.TRANSITION_CLEANUP)
        wait_for(lambda: listener.diagnostics().get('link_state') == 'unconfigured', 10,
                 what='the port to close on cleanup')
    finally:
        pty.close()


def test_driver_publishes_raw_samples_when_asked(processes, executable, wait_for, listener,
                                                 tmp_path):
    pty = Pty(tmp_path / 'accel')
    try:
        start_driver(processes, executable, pty.link, '-p', 'publish_raw:=true')
        wait_for(lambda: listener.diagnostics().get('active') == 'true', 30,
                 what='the driver to activate')
        wait_for(lambda: listener.node.count_publishers('/bacal/accel/raw') == 1, 10,
                 what='the raw publisher')
        time.sleep(0.5)
        frames = noisy_frames(np.random.default_rng(10), 0, 60)
        pty.send([encode_frame(f) for f in frames], RATE_HZ)
        wait_for(lambda: listener.diagnostics().get('raw_published') == '60', 10,
                 what='60 raw samples published')
        time.sleep(0.3)
        with listener.lock:
            raw = list(listener.raw)
        # best-effort QoS may lose a sample on a loaded machine, never alter one
        assert len(raw) >= 50
        sent = {tuple(np.array(f.counts) * SCALE) for f in frames}
        for msg in raw:
            assert msg.header.frame_id == 'block_test'
            assert (msg.vector.x, msg.vector.y, msg.vector.z) in sent
    finally:
        pty.close()


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_windows_are_published_ends_the_driver_cleanly(
        processes, executable, wait_for, listener, tmp_path, sig):
    # rclpy.init's handlers shut the context down from another thread while the reader thread
    # still published: 'handling N bytes failed: RCLError(... context is invalid)', counted as
    # an internal error. The race needs a busy reader, so stream fast and try a few times.
    rng = np.random.default_rng(5)
    frames = noisy_frames(rng, 0, 65536)
    data = b''.join(encode_frame(f) for f in frames)
    chunk = 50 * len(encode_frame(frames[0]))
    for attempt in range(3):
        with listener.lock:
            listener.imu.clear()
            listener.diag = {}
        pty = Pty(tmp_path / 'accel')
        stop = threading.Event()

        def stream():
            k = 0
            while not stop.is_set():
                try:
                    os.write(pty.master, data[k:k + chunk])
                except OSError:
                    return
                k = (k + chunk) % len(data)
                time.sleep(0.002)
        try:
            # windows of 4 frames: the reader thread publishes nearly all the time
            proc = start_driver(processes, executable, pty.link, '-p', 'window_s:=0.02')
            wait_for(lambda: listener.diagnostics().get('link_state') == 'connected', 30,
                     what='the driver to open the port')
            writer = threading.Thread(target=stream, daemon=True)
            writer.start()
            wait_for(lambda: len(listener.windows()) > 200, 20, what='windows on the topic')
            time.sleep(0.05 * attempt)
            os.killpg(proc.pid, sig)
            code = proc.wait(timeout=20.0)
        finally:
            stop.set()
            pty.close()
        log = processes.log('driver')
        assert code == 0, f'attempt {attempt}: status {code}\n{log[-3000:]}'
        for bad in ('Traceback', 'failed', 'internal_errors'):
            assert bad not in log, f'attempt {attempt}: {bad!r} in the log\n{log[-3000:]}'
