"""Time the full default demo (both faces, operator re-mount) at the demo's default speed.

    ./bacal bench demo [--output DIR] [-- extra demo args...]

Runs ``./bacal demo`` (thesis plan, 14 positions a face, 60 s settling, 200 s averages, the
simulated operator re-mounting the block in 900 s, the whole graph as separate processes over
ptys) and times it, front door included. Goal (issue 6): under 10 minutes wall time on the
2-core machine. Writes bench/demo.md and bench/demo.json (``benchlib``).
"""

import argparse
import os
from pathlib import Path
import re
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, str(Path(__file__).resolve().parent))
import benchlib  # noqa: E402, I100

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--output', type=Path, help='demo output directory (default: temporary)')
    parser.add_argument('extra', nargs='*', help='more ./bacal demo arguments (after --)')
    args = parser.parse_args()
    out = args.output or Path(tempfile.mkdtemp(prefix='bacal-demo-bench-')) / 'demo'
    subprocess.run([str(REPO / 'bacal'), 'build'], capture_output=True, check=True)
    load = os.getloadavg()[0]
    t0 = time.monotonic()
    demo = subprocess.run([str(REPO / 'bacal'), 'demo', '--output', str(out), *args.extra],
                          capture_output=True, text=True)
    total = time.monotonic() - t0
    if demo.returncode != 0:
        raise SystemExit(f'demo failed ({demo.returncode}): {demo.stderr[-2000:]}')
    found = re.search(r'calibration done in (\d+) s wall time', demo.stdout)
    plan = float(found.group(1)) if found else None
    figures = {'args': args.extra, 'load_average_before': load, 'total_s': total,
               'plan_to_calibration_s': plan, 'output': str(out)}
    lines = ['| demo args | plan start → calibration (wall) | `./bacal demo` total (wall) | '
             'load average at start |', '|---|---|---|---|',
             f'| {" ".join(args.extra) or "(defaults)"} | '
             f'{"—" if plan is None else f"{plan:.0f} s"} | {total:.0f} s | {load:.1f} |']
    benchlib.write_results('demo', figures, '\n'.join(lines), title='Demo wall time')


if __name__ == '__main__':
    main()
