"""Benchmark of accel_driver: a 1 kHz frame stream for 60 s, then a burst, over a pty.

Run with ``./bacal bench accel``. The script starts the
installed driver as a process (as ``ros2 run`` would), writes frames into a pseudo-terminal at
the given rate, subscribes to ``/bacal/accel/specific_force`` and ``/diagnostics`` in this
process and reports:

- frames dropped / corrupt as counted by the driver (must be 0: the pty loses no bytes, so any
  drop is the driver falling behind);
- CPU time of the driver process over the stream (utime + stime from /proc, % of one core);
- publish latency: from the window's stamp (node clock at its last frame) to receipt by the
  subscriber, and end to end from the write of the window's last frame into the pty.

Writes bench/accel.md and bench/accel.json (``benchlib``).
"""

import argparse
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time
import tty

from ament_index_python.packages import get_package_prefix
import numpy as np

from bacal_accel.averaging import WindowAccumulator
from bacal_accel.codec import Frame
from bacal_accel.frame1 import encode_frame, FrameDecoder

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'ros2_ws' / 'src' / 'bacal_accel'
                       / 'test'))
from accel_listener import Listener  # noqa: E402, I100
sys.path.insert(0, str(Path(__file__).resolve().parent))
import benchlib  # noqa: E402, I100

SCALE = 1e-7
TRUTH_LSB = np.array([1.2e6, -3.4e6, 98066500.0])
NOISE_LSB = 2e4


def frames_bytes(n: int, first_seq: int, rate_hz: float, seed: int) -> list[bytes]:
    """Encode ``n`` noisy frames (seeded) at ``rate_hz`` device rate."""
    rng = np.random.default_rng(seed)
    counts = np.rint(TRUTH_LSB + rng.normal(0.0, NOISE_LSB, (n, 3))).astype(np.int64)
    period_us = 1e6 / rate_hz
    return [encode_frame(Frame(seq=(first_seq + i) % 65536,
                               tick_us=int(i * period_us) % (1 << 32),
                               counts=(int(c[0]), int(c[1]), int(c[2])), temperature_c=25.0))
            for i, c in enumerate(counts)]


def stream(fd: int, chunks: list[bytes], rate_hz: float) -> np.ndarray:
    """Write the frames at ``rate_hz`` (batches every ms); return each frame's write time."""
    written = np.zeros(len(chunks))
    t0 = time.monotonic()
    wall0 = time.time() - t0
    i = 0
    while i < len(chunks):
        due = min(len(chunks), int((time.monotonic() - t0) * rate_hz) + 1)
        if due > i:
            os.write(fd, b''.join(chunks[i:due]))
            written[i:due] = wall0 + time.monotonic()
            i = due
        time.sleep(0.001)
    return written


def cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def wait(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise SystemExit(f'accel bench: timed out after {timeout:g} s waiting for {what}')


def run_phase(listener: Listener, pid: int, master: int, rate_hz: float, duration_s: float,
              window: int, first_seq: int, seed: int) -> dict[str, float]:
    """Stream one phase and measure it against the driver's counters before and after."""
    n = int(rate_hz * duration_s)
    chunks = frames_bytes(n, first_seq, rate_hz, seed)
    before_windows, before = listener.snapshot()
    cpu0, t0 = cpu_seconds(pid), time.monotonic()
    written = stream(master, chunks, rate_hz)
    ok_target = int(before.get('frames_ok', '0')) + n

    def done():
        _, diag = listener.snapshot()
        return int(diag.get('frames_ok', '0')) >= ok_target
    wait(done, 30, 'the driver to count every frame')
    cpu1, t1 = cpu_seconds(pid), time.monotonic()
    time.sleep(1.0)
    windows, after = listener.snapshot()
    new = windows[len(before_windows):]
    lead = int(before.get('frames_ok', '0')) % window
    ends = [written[k * window + window - 1 - lead] for k in range(len(new))
            if k * window + window - 1 - lead < n]
    stamp_lat = np.array([now - stamp for stamp, now in new]) * 1e3
    e2e_lat = np.array([now - end for (_, now), end in zip(new, ends)]) * 1e3

    def delta(key: str) -> int:
        return int(after.get(key, '0')) - int(before.get(key, '0'))
    return {
        'rate_hz': rate_hz, 'duration_s': duration_s, 'frames_sent': n,
        'frames_ok': delta('frames_ok'), 'frames_dropped': delta('frames_dropped'),
        'frames_corrupt': delta('frames_corrupt'), 'bytes_discarded': delta('bytes_discarded'),
        'windows': len(new), 'windows_expected': (lead + n) // window,
        'cpu_pct': 100.0 * (cpu1 - cpu0) / (t1 - t0),
        'lat_stamp_med': float(np.median(stamp_lat)), 'lat_stamp_p99': float(np.percentile(
            stamp_lat, 99)), 'lat_stamp_max': float(stamp_lat.max()),
        'lat_e2e_med': float(np.median(e2e_lat)), 'lat_e2e_p99': float(np.percentile(
            e2e_lat, 99)), 'lat_e2e_max': float(e2e_lat.max()),
    }


def data_path_throughput(n: int = 100_000, chunk: int = 4096) -> float:
    """Return the frames/s of decoder + window accumulator alone (no ROS, no port)."""
    wire = b''.join(frames_bytes(n, 0, 1000.0, 3))
    decoder, acc = FrameDecoder(), WindowAccumulator(1000, SCALE)
    t0 = time.perf_counter()
    for i in range(0, len(wire), chunk):
        for received in decoder.feed(wire[i:i + chunk]):
            acc.add(received)
    dt = time.perf_counter() - t0
    if decoder.stats.frames_ok != n:
        raise SystemExit(f'accel bench: decoded {decoder.stats.frames_ok} of {n} frames')
    return n / dt


def table(results: list[dict[str, float]]) -> str:
    rows = [
        ('frame rate (wall), Hz', 'rate_hz', '{:.0f}'),
        ('duration, s', 'duration_s', '{:.0f}'),
        ('frames sent', 'frames_sent', '{:.0f}'),
        ('frames decoded', 'frames_ok', '{:.0f}'),
        ('frames dropped (must be 0)', 'frames_dropped', '{:.0f}'),
        ('frames corrupt', 'frames_corrupt', '{:.0f}'),
        ('bytes discarded', 'bytes_discarded', '{:.0f}'),
        ('windows published / expected', None, None),
        ('driver CPU, % of one core', 'cpu_pct', '{:.1f}'),
        ('latency stamp -> receipt, median / p99 / max, ms', 'lat_stamp', None),
        ('latency last frame written -> receipt, median / p99 / max, ms', 'lat_e2e', None),
    ]
    lines = ['| quantity | ' + ' | '.join(f'phase {i + 1}' for i in range(len(results))) + ' |',
             '|---|' + '---|' * len(results)]
    for label, key, fmt in rows:
        cells = []
        for r in results:
            if key is None:
                cells.append(f'{r["windows"]} / {r["windows_expected"]}')
            elif fmt is None:
                cells.append(f'{r[key + "_med"]:.2f} / {r[key + "_p99"]:.2f} / '
                             f'{r[key + "_max"]:.2f}')
            else:
                cells.append(fmt.format(r[key]))
        lines.append(f'| {label} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rate', type=float, default=1000.0, help='frames/s of phase 1')
    parser.add_argument('--duration', type=float, default=60.0, help='s of phase 1')
    parser.add_argument('--burst-rate', type=float, default=10000.0,
                        help='frames/s of phase 2 (accelerated virtual stand); 0 skips it')
    parser.add_argument('--burst-duration', type=float, default=10.0, help='s of phase 2')
    parser.add_argument('--domain-id', type=int,
                        default=int(os.environ.get('ROS_DOMAIN_ID') or 200),
                        help='ROS_DOMAIN_ID, outside the tests (1..100) and runs (101..199)')
    args = parser.parse_args()

    exe = Path(get_package_prefix('bacal_accel')) / 'lib' / 'bacal_accel' / 'accel_driver'
    master, slave = os.openpty()
    tty.setraw(slave)
    port = os.ttyname(slave)
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    window = int(args.rate)  # window_s = 1 s at the phase-1 rate
    listener = Listener(args.domain_id, 'accel_bench_listener')
    log = open(Path(tempfile.gettempdir()) / 'bacal-accel-bench-driver.log', 'wb')
    driver = subprocess.Popen(
        [str(exe), '--ros-args', '-p', f'port:={port}', '-p', 'autostart:=true',
         '-p', f'sample_rate_hz:={args.rate}', '-p', 'window_s:=1.0'],
        env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    results = []
    try:
        wait(lambda: listener.snapshot()[1].get('active') == 'true', 30,
             'the driver to configure and activate')
        results.append(run_phase(listener, driver.pid, master, args.rate, args.duration,
                                 window, 0, 1))
        if args.burst_rate > 0:
            seq = int(args.rate * args.duration) % 65536
            results.append(run_phase(listener, driver.pid, master, args.burst_rate,
                                     args.burst_duration, window, seq, 2))
    finally:
        os.killpg(driver.pid, signal.SIGINT)
        try:
            driver.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(driver.pid, signal.SIGKILL)
        listener.close()
        os.close(slave)
        os.close(master)
    throughput = data_path_throughput()
    text = (table(results) + '\n\nPure data path (FrameDecoder.feed in 4 KiB chunks + '
            f'WindowAccumulator.add, one core): {throughput:,.0f} frames/s '
            f'({1e6 / throughput:.1f} us per frame).')
    load = os.getloadavg()
    header = (
        f'Load average after the run {load[0]:.2f} (other jobs shared the machine). Window 1 s = '
        f'{window} frames (sample_rate_hz {args.rate:g}, covariance batch_means), frames '
        'written into a pty in 1 ms batches, subscriber in the benchmark process.\n\n'
        'Phase 1 is the stand rate (1 kHz); phase 2 a burst as on the accelerated virtual '
        'stand (the windows there are still 1000 frames, so they come 10x as often). '
        'Without a simulated clock the driver back-dates a window by 1 ms (one '
        'sample_rate_hz period) per frame read after it in the same chunk, which is 10x '
        'too much at the burst rate, so in phase 2 only the end-to-end latency is '
        'meaningful; on the virtual stand the node clock runs as fast as the frames.\n\n')
    benchlib.write_results('accel', {'phases': results, 'data_path_frames_per_s': throughput,
                                     'load_average': load[0]}, header + text,
                           title='accel_driver benchmark')
    ok = all(r['frames_dropped'] == 0 and r['frames_corrupt'] == 0 for r in results)
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
