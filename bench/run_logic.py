"""Benchmark of the run logic and the replay path: does a live node keep up, is replay quick.

    ./bacal bench run_logic [--recording DIR]

Feeds a synthetic thesis-plan run (28 positions, settle 60 s, dwell 200 s, table readings at
10 Hz, accelerometer windows at 1 Hz, about 2.2 h of data) through ``RunLogic`` message by
message, as the node does, and reports messages per second and the cost per message. With
``--recording`` (e.g. a ``./bacal demo`` output's ``recording``) it also times the stages of a
replay of that recording: reading and decoding, the run logic, and ``calibrate``. Writes
bench/run_logic.md and bench/run_logic.json (``benchlib``).
"""

import argparse
import math
from pathlib import Path
import sys
import time

import numpy as np

from bacal_core.pipeline import calibrate
from bacal_core.run.dwell import RunData
from bacal_core.run.logic import RunLogic
from bacal_core.run.plan import Plan
from bacal_core.run.settings import RunSettings
from bacal_core.tools.replay import data_messages, effective_config, read_recording, run_logic_on

sys.path.insert(0, str(Path(__file__).resolve().parent))
import benchlib  # noqa: E402, I100

NS = 1_000_000_000
NOTE = ('Goal: the node keeps up with the stand’s data (11 messages per second of stand time at '
        '10 Hz readings and 1 Hz windows; 330 per wall second at 30x) with a wide margin, and a '
        'replay of a run takes seconds (bench/replay_speed.md times a whole 8 h replay). The '
        'replay itself is pass 1 + pass 2 + calibrate (the separate decode row only splits pass '
        '2’s cost). Timings vary by about 2x on this shared 2-core VM.')


def synthetic_events(seed: int = 1) -> list[tuple]:
    """Return (kind, stamp_ns, ...) of a thesis-plan run at 10 Hz / 1 Hz."""
    rng = np.random.default_rng(seed)
    plan = Plan.build()
    events: list[tuple] = []
    t = 0.0
    cov = np.eye(3) * 1e-10
    for face in (1, 2):
        events.append(('face', int(t * NS), face))
        for pos in plan.positions:
            if pos.face != face:
                continue
            for _ in range(2800):                   # 280 s: 10 s turn, settle, dwell, 10 s
                t += 0.1
                moving = _ < 100
                phi = pos.phi - (0.01 if moving else 0.0) + rng.normal(0, 1e-6)
                events.append(('angle', int(round(t * NS)), phi, 0.01 if moving else 0.0))
                if _ % 10 == 9:
                    y = 9.81 * np.array([0.7 * math.sin(pos.phi), 0.7 * math.sin(pos.phi),
                                         math.cos(pos.phi)]) + rng.normal(0, 1e-5, 3)
                    events.append(('accel', int(round(t * NS)), y, cov))
        events.append(('face', int(t * NS), 0))
    return events


def bench_logic() -> tuple[int, float, int]:
    events = synthetic_events()
    logic = RunLogic(RunSettings(), Plan.build())
    t0 = time.perf_counter()
    for kind, stamp, *payload in events:
        if kind == 'angle':
            logic.add_angle(stamp, payload[0], payload[1])
        elif kind == 'accel':
            logic.add_accel(stamp, payload[0], payload[1])
        else:
            logic.add_face(stamp, payload[0])
    logic.flush()
    return len(events), time.perf_counter() - t0, len(logic.accepted)


def bench_replay(path: Path) -> list[tuple[str, float, str]]:
    rows = []
    t0 = time.perf_counter()
    rec = read_recording(path)
    rows.append(('read face and run-input topics (pass 1)', time.perf_counter() - t0, ''))
    config = effective_config(rec, None, {})
    t0 = time.perf_counter()
    n = sum(1 for _ in data_messages(rec))
    rows.append(('read + decode the data topics', time.perf_counter() - t0, f'{n} messages'))
    t0 = time.perf_counter()
    run = run_logic_on(rec, config)
    rows.append(('read + decode again and run logic (pass 2)', time.perf_counter() - t0,
                 f'{len(run.selected)} dwells'))
    data = RunData(dwells=[r.to_dwell() for r in run.selected], stand=config.stand())
    t0 = time.perf_counter()
    calibrate(data, config.options(), config.priors(), {})
    rows.append(('calibrate (estimate, consider covariance, diagnostics)',
                 time.perf_counter() - t0, ''))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--recording', type=Path, help='a recording to time replay on')
    args = parser.parse_args()
    n, seconds, dwells = bench_logic()
    lines = ['| step | messages | seconds | messages/s | per message |',
             '|---|---:|---:|---:|---:|',
             f'| RunLogic, synthetic thesis run ({dwells} dwells) | {n} | {seconds:.2f} | '
             f'{n / seconds:,.0f} | {1e6 * seconds / n:.1f} us |']
    figures: dict = {'logic': {'messages': n, 'seconds': seconds, 'dwells': dwells}}
    if args.recording:
        stages = bench_replay(args.recording)
        figures['replay'] = [{'stage': name, 'seconds': sec, 'note': note}
                             for name, sec, note in stages]
        lines += ['', f'Replay stages of `{args.recording}`:', '',
                  '| replay stage | seconds | note |', '|---|---:|---|']
        lines += [f'| {name} | {sec:.2f} | {note} |' for name, sec, note in stages]
    lines += ['', NOTE]
    benchlib.write_results('run_logic', figures, '\n'.join(lines),
                           title='run_logic: run-logic throughput and replay stages')


if __name__ == '__main__':
    main()
