"""Measure whether the virtual stand's emulators keep up at the demo's speed factors.

    ./bacal bench virtual_stand [--seconds 5]

1. Simulation cost: simulated seconds per process CPU second of ``VirtualStand.advance``
   (physics, noise, frame encoding, pty writes) with a reader draining the accel pty, 0.3 s
   simulated steps.
2. Paced run at speeds 30 and 100 (the node's loop shape: advance every 10 ms of wall time),
   with a reader thread decoding the accel pty with ``bacal_accel.frame1.FrameDecoder``:
   frames per wall second delivered and every decoder error counter.
Writes bench/virtual_stand.md and bench/virtual_stand.json (``benchlib``).
"""

import argparse
from pathlib import Path
import sys
import tempfile
import threading
import time

import serial

from bacal_accel.frame1 import FrameDecoder
from bacal_sim.scenario import load_scenario
from bacal_sim.stand import VirtualStand

sys.path.insert(0, str(Path(__file__).resolve().parent))
import benchlib  # noqa: E402, I100

SCENARIO = Path(__file__).resolve().parents[1] / 'ros2_ws' / 'src' / 'bacal_sim' / 'scenarios' \
    / 'short.yaml'

NOTE = ('The node paces the same loop with 10 ms wall ticks (`--clock-rate 100`) and publishes '
        '`/clock` besides; the demo runs at speed 40 (4000 frames/s on the accel pty). Frames are '
        'written in one batch per tick without blocking: a reader that is gone or too slow costs '
        'dropped bytes, counted in `accel_bytes_dropped` on `/diagnostics`, never a stalled '
        'simulation. CPU figures are upper bounds on this shared 2-core machine.')


class Reader(threading.Thread):
    """Drain and decode the accel pty."""

    def __init__(self, path: Path) -> None:
        super().__init__(daemon=True)
        self.port = serial.Serial(str(path), timeout=0.05)
        self.decoder = FrameDecoder()
        self.frames = 0
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            data = self.port.read(self.port.in_waiting or 1)
            if data:
                self.frames += len(self.decoder.feed(data))
        self.port.close()


def simulation_cost(seconds: float) -> float:
    """Return simulated seconds per CPU second of advance() at 0.3 s steps (speed 30 ticks)."""
    with tempfile.TemporaryDirectory() as tmp:
        stand = VirtualStand(load_scenario(SCENARIO), seed=1, tty_dir=Path(tmp))
        stand.start()
        reader = Reader(Path(tmp) / 'accel')
        reader.start()
        t = 0.0
        cpu0 = time.process_time()
        wall0 = time.monotonic()
        while time.monotonic() - wall0 < seconds:
            t += 0.3
            stand.advance(t)
        cpu = time.process_time() - cpu0
        reader.stop.set()
        reader.join()
        stand.close()
        return t / cpu


def paced(speed: float, seconds: float) -> dict[str, float]:
    """Run at ``speed`` with 10 ms wall ticks; return frame rate and decoder counters."""
    with tempfile.TemporaryDirectory() as tmp:
        stand = VirtualStand(load_scenario(SCENARIO), seed=1, tty_dir=Path(tmp))
        stand.start()
        reader = Reader(Path(tmp) / 'accel')
        reader.start()
        wall0 = time.monotonic()
        cpu0 = time.process_time()
        next_tick = wall0
        while time.monotonic() - wall0 < seconds:
            stand.advance(speed * (time.monotonic() - wall0))
            next_tick += 0.01
            time.sleep(max(0.0, next_tick - time.monotonic()))
        wall = time.monotonic() - wall0
        cpu = time.process_time() - cpu0
        time.sleep(0.2)
        reader.stop.set()
        reader.join()
        stats = reader.decoder.stats
        counters = stand.counters()
        stand.close()
        return {'speed': speed, 'frames_per_s': reader.frames / wall,
                'expected_per_s': speed * 100.0, 'cpu_share': cpu / wall,
                'corrupt': stats.frames_corrupt, 'dropped': stats.frames_dropped,
                'discarded': stats.bytes_discarded,
                'pty_bytes_dropped': counters['accel_bytes_dropped']}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=5.0)
    args = parser.parse_args()
    rate = simulation_cost(args.seconds)
    rows = [paced(speed, args.seconds) for speed in (30.0, 100.0)]
    lines = [f'{args.seconds:g} s per measurement.', '', '| measurement | result |',
             '|---|---|', f'| simulation cost (100 Hz block, 0.3 s steps) | {rate:.0f} simulated '
             's per process CPU s (stand + decoding reader) |']
    for r in rows:
        lines += [f'| speed {r["speed"]:g}: frames delivered | {r["frames_per_s"]:.0f} /s '
                  f'(expected {r["expected_per_s"]:.0f} /s) |',
                  f'| speed {r["speed"]:g}: CPU, stand + decoding reader thread | '
                  f'{100 * r["cpu_share"]:.1f} % of a core |',
                  f'| speed {r["speed"]:g}: decoder errors (corrupt / dropped / bytes discarded) '
                  f'| {r["corrupt"]} / {r["dropped"]} / {r["discarded"]} |',
                  f'| speed {r["speed"]:g}: bytes dropped on a full pty | '
                  f'{r["pty_bytes_dropped"]} |']
    lines += ['', NOTE]
    benchlib.write_results('virtual_stand', {'seconds': args.seconds,
                                             'simulated_s_per_cpu_s': rate, 'paced': rows},
                           '\n'.join(lines), title='Virtual stand benchmark')
    return 0


if __name__ == '__main__':
    sys.exit(main())
