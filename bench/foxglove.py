"""What the live Foxglove view costs a run: the demo with and without ``--foxglove``.

``./bacal bench foxglove [--runs 2] [--speed 60] [--scenario short]``

Each run is ``./bacal demo`` on the scenario; the ``--foxglove`` runs have a viewer connected
the whole time (``tests/foxglove_client``, Foxglove's own protocol client, subscribed to every
channel and decoding every message), which is the case that costs something: without a client
the server subscribes to nothing. Reported per run: the demo's plan-start → calibration wall
time, the whole command's wall time, the accelerometer windows dropped and frames lost (the
driver's last counters on ``/diagnostics`` in the recording), the dwells accepted and rejected,
and the messages the viewer decoded. Writes bench/foxglove.md and .json (``benchlib``).
"""

import argparse
import json
from pathlib import Path
import re
import socket
import subprocess
import sys
import tempfile
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import deserialize_message

from bacal_core.recording.reader import Bag
from bacal_core.run import topics

sys.path.insert(0, str(Path(__file__).resolve().parent))
import benchlib  # noqa: E402, I100

REPO = Path(__file__).resolve().parents[1]
CLIENT = REPO / 'tests' / 'foxglove_client'
#: Driver counters summed as "windows dropped" and as "frames lost".
WINDOWS = ('windows_dropped_gap', 'windows_dropped_status', 'windows_dropped_clock')
FRAMES = ('frames_dropped', 'frames_corrupt', 'frames_malformed')


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(('127.0.0.1', 0))
        return sock.getsockname()[1]


def accel_counters(recording: Path) -> dict[str, int]:
    """Return the accelerometer driver's last counters on /diagnostics in ``recording``."""
    last: dict[str, int] = {}
    for raw in Bag(recording).raw_messages([topics.DIAGNOSTICS]):
        for status in deserialize_message(raw.data, DiagnosticArray).status:
            if status.name.split(':')[0].lstrip('/') == 'accel_driver':
                last = {kv.key: int(kv.value) for kv in status.values if kv.value.isdigit()}
    return last


def run(out: Path, args: argparse.Namespace, foxglove: bool) -> dict:
    command = [str(REPO / 'bacal'), 'demo', '--output', str(out), '--scenario', args.scenario,
               '--speed', str(args.speed)]
    viewer = None
    if foxglove:
        port = free_port()
        command += ['--foxglove', f'127.0.0.1:{port}']
        viewer = subprocess.Popen(['node', str(CLIENT / 'client.js'), f'ws://127.0.0.1:{port}',
                                   '--duration', '3600', '--connect-timeout', '300'],
                                  stdout=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    demo = subprocess.run(command, capture_output=True, text=True)
    total = time.monotonic() - t0
    if demo.returncode != 0:
        raise SystemExit(f'demo failed ({demo.returncode}): {demo.stderr[-2000:]}')
    plan = float(re.search(r'calibration done in (\d+) s wall time', demo.stdout).group(1))
    decoded = None
    if viewer is not None:
        seen = json.loads(viewer.communicate(timeout=120)[0])
        decoded = sum(t['count'] - t['errors'] for t in seen['topics'].values())
    counters = accel_counters(out / 'recording')
    return {'foxglove': foxglove, 'plan_s': plan, 'total_s': total,
            'windows_dropped': sum(counters.get(k, 0) for k in WINDOWS),
            'frames_lost': sum(counters.get(k, 0) for k in FRAMES),
            'windows': counters.get('windows_published', 0), 'decoded': decoded}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=2, help='runs of each kind (default 2)')
    parser.add_argument('--speed', type=float, default=60.0, help='demo speed (default 60)')
    parser.add_argument('--scenario', default='short', help='demo scenario (default short)')
    args = parser.parse_args()
    if not (CLIENT / 'node_modules').is_dir():
        subprocess.run(['npm', 'ci', '--no-audit', '--no-fund'], cwd=CLIENT, check=True)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.runs):
            for foxglove in (False, True):  # interleaved, so load drifts hit both alike
                results.append(run(Path(tmp) / f'run{i}-{int(foxglove)}', args, foxglove))
    load = Path('/proc/loadavg').read_text().split()[0]
    lines = [f'scenario {args.scenario}, speed {args.speed:g}, {args.runs} runs each; load '
             f'average {load} at the end', '',
             '| run | --foxglove (viewer subscribed to all) | plan → calibration, wall s | '
             '`./bacal demo` total, wall s | windows published | windows dropped | frames lost '
             '| messages the viewer decoded |', '|---|---|---|---|---|---|---|---|']
    lines += [f'| {i} | {"yes" if r["foxglove"] else "no"} | {r["plan_s"]:.0f} | '
              f'{r["total_s"]:.1f} | {r["windows"]} | {r["windows_dropped"]} | '
              f'{r["frames_lost"]} | {"—" if r["decoded"] is None else r["decoded"]} |'
              for i, r in enumerate(results, 1)]
    benchlib.write_results('foxglove', {'scenario': args.scenario, 'speed': args.speed,
                                        'runs': results}, '\n'.join(lines),
                           title='What the live Foxglove view costs a run')


if __name__ == '__main__':
    main()
