#!/usr/bin/env bash
# Wall time of the full default demo (thesis plan, 14 positions a face, 60 s settling, 200 s
# averages, simulated operator with a 900 s re-mount) at the demo's default speed.
# usage: bench/demo/run_demo.sh [OUTPUT_DIR] [extra demo args...]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
OUT="${1:-$(mktemp -d)/demo}"
shift || true
"$ROOT/bacal" build >/dev/null 2>&1
nproc_now="$(nproc)"
load="$(cut -d' ' -f1 /proc/loadavg)"
t0=$(date +%s.%N)
"$ROOT/bacal" demo --output "$OUT" "$@" >"$OUT.stdout" 2>"$OUT.stderr"
t1=$(date +%s.%N)
wall=$(python3 -c "print(f'{$t1 - $t0:.0f}')")
echo "demo wall time: ${wall} s (cores: $nproc_now, load before: $load) -> $OUT"
grep -E "calibration done|^  " "$OUT.stdout" || true
