"""Benchmark the turntable link: codec cost and MEAS? round trips over a pty.

Run: ``./bacal bench turntable_link [--seconds S]``; it writes bench/turntable_link.md and
.json (``benchlib``). The round trip is the driver's TableClient over
pyserial against a responder thread that answers MEAS? with the codec's device side, so it
bounds the poll rate the driver can hold on this machine (the node adds its executor on top).
"""

import argparse
import os
from pathlib import Path
import select
import statistics
import sys
import threading
import time
import tty

import serial

from bacal_turntable import scpi
from bacal_turntable.codec import get_dialect, Measurement, Status, TableClient

sys.path.insert(0, str(Path(__file__).resolve().parent))
import benchlib  # noqa: E402, I100


NOTE = ('A pty has no line rate. On a real 115200 Bd 8N1 line a MEAS? transaction moves 6 + 28 '
        'bytes = 340 bit times = 2.95 ms, so the wire, not the codec, limits polling to about '
        '300 Hz; the default `poll_rate_hz` of 20 uses 6 % of that line. The poll rate the '
        'driver node holds: bench/turntable_node_rate.md.')


def codec_rate(seconds: float) -> tuple[float, float]:
    """Return (µs per MEAS? reply format+parse, µs per command parse)."""
    reading = Measurement(45.123456789, -0.5, Status(motorised=True, remote=True))
    n = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(1000):
            scpi.parse_measurement(scpi.format_measurement(reading)[:-1])
        n += 1000
    reply_us = (time.perf_counter() - start) / n * 1e6
    n = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(1000):
            scpi.parse_command(b'MOVE +12.50000000')
        n += 1000
    return reply_us, (time.perf_counter() - start) / n * 1e6


def responder(master: int, stop: threading.Event) -> None:
    """Answer every MEAS? line on the pty master with a fixed reading."""
    splitter = scpi.LineSplitter(scpi.MAX_LINE)
    reply = scpi.format_measurement(Measurement(45.0, 0.0, Status()))
    while not stop.is_set():
        readable, _, _ = select.select([master], [], [], 0.05)
        if readable:
            splitter.feed(os.read(master, 4096))
            while splitter.pop() is not None:
                os.write(master, reply)


def round_trips(seconds: float) -> list[float]:
    """Return the durations (s) of MEAS? transactions over a pty for ``seconds``."""
    master, slave = os.openpty()
    tty.setraw(slave)
    stop = threading.Event()
    thread = threading.Thread(target=responder, args=(master, stop), daemon=True)
    thread.start()
    port = serial.serial_for_url(os.ttyname(slave), baudrate=115200, timeout=0.5)
    client = TableClient(port, get_dialect('bacal-scpi/1'))
    times = []
    try:
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            t0 = time.perf_counter()
            client.measure()
            times.append(time.perf_counter() - t0)
    finally:
        stop.set()
        thread.join()
        port.close()
        os.close(master)
        os.close(slave)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=3.0)
    args = parser.parse_args()
    reply_us, command_us = codec_rate(args.seconds / 3)
    times = sorted(round_trips(args.seconds))
    median = statistics.median(times) * 1e3
    p99 = times[int(0.99 * (len(times) - 1))] * 1e3
    rate = len(times) / sum(times)
    lines = [f'{args.seconds:g} s per measurement.', '', '| measurement | result |', '|---|---|',
             f'| MEAS? reply format + parse (codec only) | {reply_us:.1f} µs |',
             f'| MOVE command parse (device side) | {command_us:.1f} µs |',
             f'| MEAS? round trip over a pty, median | {median:.3f} ms |',
             f'| MEAS? round trip over a pty, 99th percentile | {p99:.3f} ms |',
             f'| MEAS? round trips per second (one client, back to back) | {rate:.0f} /s |',
             '', NOTE]
    figures = {'seconds': args.seconds, 'reply_us': reply_us, 'command_us': command_us,
               'round_trip_median_ms': median, 'round_trip_p99_ms': p99,
               'round_trips_per_s': rate}
    benchlib.write_results('turntable_link', figures, '\n'.join(lines),
                           title='Turntable link benchmark')


if __name__ == '__main__':
    main()
