"""Soak: a working day of stand time at high speed, the full graph, every process watched.

``./bacal env -- python bench/soak.py [--scenario bench/soak_scenario.yaml] [--speed 30]``

Runs ``./bacal demo`` on the soak scenario (a time-symmetric plan that lasts more than 10 h of
simulated time) as a subprocess and, every ``--interval`` wall seconds, reads the resident memory
(``VmRSS`` of ``/proc/PID/status``), the open file descriptors (``/proc/PID/fd``) and the threads
of every process of the graph, found as the demo's descendants whose executable is an installed
bacal node (``.../lib/<package>/<executable>``). When the demo has ended it checks:

- memory and descriptors flat: per process the least-squares slope in MB per hour of simulated
  time, from the end of the first simulated hour (start-up: imports, first estimate) to the end
  of the plan (before the final estimate and the shutdown), and start, end and maximum; when
  the first estimate comes later than that hour (a plan that visits one face for hours), the
  fit starts at it, because the first estimate's imports and working memory are start-up too;
- no drops: the last counters of every node on ``/diagnostics`` in the recording (frames and
  windows dropped by the accelerometer driver, link drops and errors of the turntable driver,
  bytes dropped on the ptys by the virtual stand, messages the recorder dropped), the dwells the
  estimator rejected, and the recorded message counts against what the drivers published and
  against the device rates over the recorded span;
- the recording complete: every message read and decoded with ``bacal_core.recording.reader``
  (no warning, no lost byte), its counts equal to ``metadata.yaml`` and to
  ``bacal_recording info --json``; the replay of the recording equal to the live calibration;
- the calibration accepted: the demo's and the replay's exit status 0.

Writes bench/soak.md and bench/soak.json (``benchlib.write_results``); exit status 1 when any
check fails, so a leak or a drop is not missed in a log.
"""

import argparse
from dataclasses import dataclass
import json
import math
import os
from pathlib import Path
import re
import subprocess
import sys
import tempfile
import time
from typing import Any, Iterable, Sequence

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent
sys.path.append(str(BENCH))  # benchlib, when imported by a test
from benchlib import write_results  # noqa: E402

DEFAULT_SCENARIO = BENCH / 'soak_scenario.yaml'
#: An installed node's command line: ``[python] .../install/<pkg>/lib/<pkg>/<executable> ...``.
NODE_PATH = re.compile(r'/lib/(?P<package>bacal_\w+)/(?P<exe>\w+)$')
#: Simulated hours excluded from the slope at the start (imports, first estimates), default.
WARMUP_H = 1.0
#: Largest growth over a 10 h run still called flat: resident memory [MB], descriptors.
FLAT_MB_PER_10H = 5.0
#: Messages a stream may differ from a driver's counter at the diagnostics that carried it.
SLACK_MESSAGES = 5
#: Accelerometer and turntable counters that count lost or rejected data.
ACCEL_LOSSES = ('frames_dropped', 'frames_corrupt', 'frames_malformed', 'seq_gaps', 'seq_jumps',
                'bytes_discarded', 'windows_dropped_gap', 'windows_dropped_clock',
                'internal_errors', 'link_losses')
TURNTABLE_LOSSES = ('link_drops', 'reconnects', 'stale_lines', 'polls_without_clock')


# --------------------------------------------------------------------------- sampling


@dataclass(frozen=True)
class Sample:
    """One reading of one process.

    Attributes
    ----------
    t : float
        Wall time of the reading, ``time.time()`` [s].
    name, pid : str, int
        Executable name and process id.
    rss_kb : int
        Resident set size ``VmRSS`` [kB].
    fds, threads : int
        Open file descriptors and threads.
    cpu_s : float
        CPU time used so far, user + system [s].
    """

    t: float
    name: str
    pid: int
    rss_kb: int
    fds: int
    threads: int
    cpu_s: float = 0.0


def node_name(cmdline: Sequence[str]) -> str | None:
    """Return the executable of an installed bacal node from its argv, else None.

    ``[python, .../install/bacal_sim/lib/bacal_sim/virtual_stand, ...]`` → ``'virtual_stand'``;
    the interpreter, ``bash``, ``flock`` or ``colcon`` → None.
    """
    for arg in list(cmdline)[:2]:
        match = NODE_PATH.search(arg)
        if match:
            return match.group('exe')
    return None


def children_map(proc: Path = Path('/proc')) -> dict[int, list[int]]:
    """Return parent pid → child pids of every process visible in ``proc``."""
    out: dict[int, list[int]] = {}
    for entry in proc.iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / 'stat').read_text()
        except OSError:
            continue  # exited meanwhile
        # comm may hold spaces and parentheses: the fields after the last ')' are fixed
        ppid = int(stat[stat.rindex(')') + 2:].split()[1])
        out.setdefault(ppid, []).append(int(entry.name))
    return out


def descendants(root: int, proc: Path = Path('/proc')) -> list[int]:
    """Return the pids of every descendant of ``root`` (not ``root`` itself)."""
    tree = children_map(proc)
    out: list[int] = []
    todo = list(tree.get(root, []))
    while todo:
        pid = todo.pop()
        out.append(pid)
        todo.extend(tree.get(pid, []))
    return sorted(out)


def read_process(pid: int, t: float, proc: Path = Path('/proc')) -> Sample | None:
    """Return the sample of process ``pid`` if it is a bacal node, else None (or gone)."""
    base = proc / str(pid)
    try:
        name = node_name((base / 'cmdline').read_bytes().decode(errors='replace')
                         .split('\0'))
        if name is None:
            return None
        fields = {}
        for line in (base / 'status').read_text().splitlines():
            key, _, value = line.partition(':')
            fields[key] = value.split()
        fds = len(os.listdir(base / 'fd'))
        stat = (base / 'stat').read_text()
        ticks = stat[stat.rindex(')') + 2:].split()
        cpu_s = (int(ticks[11]) + int(ticks[12])) / os.sysconf('SC_CLK_TCK')
    except (OSError, ValueError):
        return None  # exited between the listing and the reads
    if 'VmRSS' not in fields:
        return None  # a zombie has no memory left to report
    return Sample(t, name, pid, int(fields['VmRSS'][0]), fds, int(fields['Threads'][0]),
                  cpu_s)


def sample_tree(root: int, t: float, proc: Path = Path('/proc')) -> list[Sample]:
    """Return a sample of the bacal nodes among ``root`` and its descendants at wall time t."""
    out = []
    for pid in [root, *descendants(root, proc)]:
        sample = read_process(pid, t, proc)
        if sample is not None:
            out.append(sample)
    return out


def slope(x: Sequence[float], y: Sequence[float]) -> float:
    """Return the least-squares slope dy/dx of the points (x, y); nan for < 2 distinct x."""
    n = len(x)
    if n < 2:
        return math.nan
    mx, my = sum(x) / n, sum(y) / n
    sxx = sum((a - mx) ** 2 for a in x)
    if sxx == 0.0:
        return math.nan
    return sum((a - mx) * (b - my) for a, b in zip(x, y)) / sxx


def summarise(samples: Iterable[Sample], t0: float, speed: float, fit_from_h: float,
              fit_to_h: float) -> dict[str, dict[str, Any]]:
    """Summarise the samples per process (name, or name#pid when a name has several pids).

    Parameters
    ----------
    samples : iterable of Sample
    t0 : float
        Wall time at which simulated time started [s, ``time.monotonic``].
    speed : float
        Simulated seconds per wall second.
    fit_from_h, fit_to_h : float
        Simulated-time interval of the slope fit [h].

    Returns
    -------
    dict
        Per process: ``pid``, ``samples``, ``rss_mb`` {start, end, max, at_fit_start}, ``fds``
        and ``threads`` {start, end, max}, ``rss_slope_mb_per_h`` and ``fds_slope_per_h`` over
        the fit interval (per simulated hour), ``fit_samples``, ``first_h``/``last_h``.
        ``end`` is the last sample inside the fit interval.
    """
    by_pid: dict[int, list[Sample]] = {}
    for s in samples:
        by_pid.setdefault(s.pid, []).append(s)
    names = [ss[0].name for ss in by_pid.values()]
    out: dict[str, dict[str, Any]] = {}
    for pid, ss in sorted(by_pid.items(), key=lambda kv: kv[1][0].t):
        name = ss[0].name if names.count(ss[0].name) == 1 else f'{ss[0].name}#{pid}'
        hours = [(s.t - t0) * speed / 3600.0 for s in ss]
        fit = [(h, s) for h, s in zip(hours, ss) if fit_from_h <= h <= fit_to_h]
        fh = [h for h, _ in fit]
        rss_fit = [s.rss_kb / 1024.0 for _, s in fit]
        last = fit[-1][1] if fit else ss[-1]
        out[name] = {
            'pid': pid, 'samples': len(ss), 'fit_samples': len(fit),
            'first_h': round(hours[0], 3), 'last_h': round(hours[-1], 3),
            'rss_mb': {'start': round(ss[0].rss_kb / 1024.0, 1),
                       'at_fit_start': round(rss_fit[0], 1) if fit else None,
                       'end': round(last.rss_kb / 1024.0, 1),
                       'max': round(max(s.rss_kb for s in ss) / 1024.0, 1)},
            'fds': {'start': ss[0].fds, 'at_fit_start': fit[0][1].fds if fit else None,
                    'end': last.fds, 'max': max(s.fds for s in ss)},
            'threads': {'start': ss[0].threads, 'end': last.threads,
                        'max': max(s.threads for s in ss)},
            'cpu_percent': (round(100.0 * (ss[-1].cpu_s - ss[0].cpu_s) / (ss[-1].t - ss[0].t), 1)
                            if ss[-1].t > ss[0].t else None),
            'rss_slope_mb_per_h': slope(fh, rss_fit),
            'fds_slope_per_h': slope(fh, [float(s.fds) for _, s in fit]),
        }
    return out


def series(samples: Iterable[Sample], t0: float, speed: float) -> dict[str, list[list[float]]]:
    """Return per pid [simulated h, RSS MB, fds, CPU s] of every sample, for a later look."""
    out: dict[str, list[list[float]]] = {}
    for s in samples:
        out.setdefault(f'{s.name}#{s.pid}', []).append(
            [round((s.t - t0) * speed / 3600.0, 4), round(s.rss_kb / 1024.0, 2), s.fds,
             round(s.cpu_s, 2)])
    return out


def is_flat(proc: dict[str, Any]) -> bool:
    """Return True when a process grew neither memory nor descriptors over the fit interval."""
    rss = proc['rss_slope_mb_per_h']
    return (proc['fit_samples'] >= 10 and math.isfinite(rss)
            and rss * 10.0 <= FLAT_MB_PER_10H
            and proc['fds']['end'] <= proc['fds']['at_fit_start'])


# --------------------------------------------------------------------------- the run


def run_demo(args: argparse.Namespace, out: Path) -> dict[str, Any]:
    """Start the demo, sample its processes until it ends; return the samples and times."""
    command = [str(REPO / 'bacal'), 'demo', '--scenario', str(args.scenario), '--speed',
               repr(args.speed), '--output', str(out / 'run'), '--timeout', repr(args.timeout)]
    stdout = (out / 'demo.stdout').open('w')
    stderr = (out / 'demo.stderr').open('w')
    t_start = time.time()
    demo = subprocess.Popen(command, stdout=stdout, stderr=stderr, start_new_session=True)
    samples: list[Sample] = []
    loads: list[tuple[float, float]] = []
    t_sim0 = t_plan = None
    try:
        while demo.poll() is None:
            now = time.time()
            got = sample_tree(demo.pid, now)
            samples += got
            loads.append((now, float(Path('/proc/loadavg').read_text().split()[0])))
            if t_sim0 is None and any(s.name == 'virtual_stand' for s in got):
                t_sim0 = now
            if t_plan is None and 'plan complete' in (out / 'demo.stdout').read_text():
                t_plan = now
            time.sleep(max(0.0, args.interval - (time.time() - now)))
    except BaseException:
        os.killpg(demo.pid, 2)  # SIGINT: the demo stops the graph, the recorder last
        demo.wait(60)
        raise
    finally:
        stdout.close()
        stderr.close()
    return {'command': command, 'returncode': demo.returncode, 'samples': samples,
            'loads': loads, 't_start': t_start, 't_sim0': t_sim0, 't_plan': t_plan,
            't_end': time.time(),
            'stdout': (out / 'demo.stdout').read_text(),
            'stderr': (out / 'demo.stderr').read_text()}


# --------------------------------------------------------------------------- the recording


def median(values: Sequence[float]) -> float:
    """Return the median of a non-empty sequence."""
    ordered = sorted(values)
    n = len(ordered)
    return ordered[n // 2] if n % 2 else 0.5 * (ordered[n // 2 - 1] + ordered[n // 2])


def loss_events(series: Sequence[tuple[float, int, int]], epoch: float, t_sim0: float,
                speed: float, loads: Sequence[tuple[float, float]]) -> list[dict[str, Any]]:
    """Return where the accelerometer driver's frames_dropped grew, with the load meanwhile.

    ``series`` is (log time [s of /clock], frames_dropped, windows_dropped_gap) of its
    diagnostics; a loss at simulated time t happened at wall time t_sim0 + t / speed.
    """
    out = []
    for (_, f0, w0), (log, f1, w1) in zip(series, series[1:]):
        if f1 > f0 or w1 > w0:
            sim = log - epoch
            wall = t_sim0 + sim / speed
            load = min(loads, key=lambda tl: abs(tl[0] - wall))[1] if loads else None
            out.append({'sim_h': round(sim / 3600.0, 3), 'frames_dropped': f1 - f0,
                        'windows_dropped_gap': w1 - w0, 'load_average': load})
    return out


def stamp_s(msg: Any) -> float:
    """Return a message's header stamp [s]."""
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def number(text: str) -> Any:
    """Return a diagnostics value as an int or float when it is one, else the text."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def read_recording(path: Path) -> dict[str, Any]:
    """Read every message of the recording; return counts, stamps, diagnostics, last status."""
    from bacal_core.recording.reader import Bag
    from bacal_core.run import topics
    from bacal_core.run.status import RunStatus

    counts: dict[str, int] = {}
    stamps: dict[str, list[float]] = {topics.SPECIFIC_FORCE: [], topics.ANGLE: []}
    logged: dict[str, list[float]] = {topics.SPECIFIC_FORCE: [], topics.ANGLE: []}
    diagnostics: dict[str, dict[str, Any]] = {}
    diag_time: dict[str, float] = {}
    stand_dropped: list[tuple[float, int]] = []
    stand_clock: list[tuple[float, float, float]] = []
    accel_losses: list[tuple[float, int, int]] = []
    accel_first: dict[str, Any] | None = None
    first_estimate = math.nan
    status = None
    with Bag(path) as bag:
        for topic, log_ns, msg in bag.messages():
            counts[topic] = counts.get(topic, 0) + 1
            if topic in stamps:
                stamps[topic].append(stamp_s(msg))
                logged[topic].append(log_ns * 1e-9)
            elif topic == topics.DIAGNOSTICS:
                for st in msg.status:
                    node = st.name.split(':')[0].lstrip('/')
                    values = {kv.key: number(kv.value) for kv in st.values}
                    diagnostics[node] = values
                    diag_time[node] = log_ns * 1e-9
                    if node == 'accel_driver':
                        accel_first = accel_first or values
                        accel_losses.append((log_ns * 1e-9, values.get('frames_dropped', 0),
                                             values.get('windows_dropped_gap', 0)))
                    if node == 'virtual_stand':
                        stand_clock.append((stamp_s(msg), float(values['sim_time_s']),
                                            log_ns * 1e-9))
                        stand_dropped.append((log_ns * 1e-9,
                                              values.get('accel_bytes_dropped', 0)
                                              + values.get('turntable_bytes_dropped', 0)))
            elif topic == topics.STATUS:
                status = msg.data
            elif topic == topics.ESTIMATE_PARAMETERS and math.isnan(first_estimate):
                first_estimate = log_ns * 1e-9
        indexed = {name: info.message_count for name, info in bag.topics.items()
                   if info.message_count}
        info_counts = None
        if bag.info is not None:
            info_counts = {t['topic_metadata']['name']: t['message_count']
                           for t in bag.info['topics_with_message_count'] if t['message_count']}
        time_range = bag.time_range
        out = {'counts': counts, 'metadata_counts': info_counts, 'indexed_counts': indexed,
               'warnings': list(bag.warnings), 'lost_bytes': bag.lost_bytes,
               'files': [p.name for p in bag.files],
               'size_bytes': sum(p.stat().st_size for p in bag.files),
               'span_h': ((time_range.end_ns - time_range.start_ns) / 3.6e12
                          if time_range else 0.0)}
    last = RunStatus.parse(status) if status else None
    # bytes the stand wrote before a driver opened its pty are not data lost in the run: count
    # from the first stand diagnostics after the first window
    first = logged[topics.SPECIFIC_FORCE][0] if logged[topics.SPECIFIC_FORCE] else math.inf
    after = [n for t, n in stand_dropped if t >= first]
    out.update(stamps=stamps, logged=logged, stand_clock=stand_clock, accel_losses=accel_losses,
               first_estimate_log_s=first_estimate, accel_first_diagnostics=accel_first,
               diagnostics=diagnostics, diag_time=diag_time,
               stand_bytes_dropped_in_run=(after[-1] - after[0]) if after else None,
               status=None if last is None else last.to_dict())
    return out


def stream_figures(stamps: Sequence[float], logged: Sequence[float],
                   diag_time: float | None) -> dict[str, Any]:
    """Count, span, rate and largest gap of a stream, and its count logged up to ``diag_time``.

    ``stamps`` are the header stamps, ``logged`` the recorder's log times (both simulated s).
    """
    if len(stamps) < 2:
        return {'count': len(stamps)}
    gaps = [b - a for a, b in zip(stamps, stamps[1:])]
    span = stamps[-1] - stamps[0]
    half = stamps[0] + span / 2.0
    first = sum(1 for s in stamps if s < half)
    return {'count': len(stamps), 'span_h': span / 3600.0, 'rate_hz': (len(stamps) - 1) / span,
            'rate_first_half_hz': first / (span / 2.0),
            'rate_second_half_hz': (len(stamps) - first) / (span / 2.0),
            'largest_gap_s': max(gaps),
            'count_to_last_diagnostics': (None if diag_time is None
                                          else sum(1 for t in logged if t <= diag_time))}


def info_json(path: Path) -> dict[str, int]:
    """Return the per-topic counts ``bacal_recording info --json`` reports (topics with any)."""
    done = subprocess.run([str(REPO / 'bacal'), 'info', str(path), '--json'],
                          capture_output=True, text=True, timeout=600, check=True)
    return {name: t['count'] for name, t in json.loads(done.stdout)['topics'].items()
            if t['count']}


def replay(run: Path, target: Path) -> dict[str, Any]:
    """Re-estimate the recording; return the exit status and the largest differences."""
    from bacal_core.files.calfile import read_calibration

    t0 = time.monotonic()
    done = subprocess.run([str(REPO / 'bacal'), 'replay', str(run / 'recording'),
                           '--params-file', str(run / 'stand.yaml'), '--output', str(target)],
                          capture_output=True, text=True, timeout=1800)
    wall = time.monotonic() - t0
    out: dict[str, Any] = {'returncode': done.returncode, 'wall_s': round(wall, 1),
                           'stderr_tail': done.stderr.strip().splitlines()[-3:]}
    if not target.is_file():
        return out
    live, again = read_calibration(run / 'calibration.yaml'), read_calibration(target)
    out['same_parameters'] = list(again.names) == list(live.names)
    worst = 0.0
    for name in live.names:
        for a, b in ((live.values[name], again.values.get(name, math.nan)),
                     (live.sigmas[name], again.sigmas.get(name, math.nan))):
            worst = max(worst, abs(a - b) / max(abs(a), abs(b), 1e-300))
    out['max_rel_difference'] = worst
    out['max_abs_difference_C'] = max(
        abs(x - y) for r1, r2 in zip(live.C_stand_block, again.C_stand_block)
        for x, y in zip(r1, r2))
    return out


def acceptance(path: Path) -> dict[str, Any] | None:
    """Return the ``acceptance`` section of a calibration file, None without the file."""
    import yaml
    if not path.is_file():
        return None
    return yaml.safe_load(path.read_text()).get('acceptance')


# --------------------------------------------------------------------------- report


def opened_mid_frame(first: dict[str, Any]) -> int:
    """Return the bytes the accel driver discarded because it opened the stream mid-frame.

    ``first`` is the driver's first ``/diagnostics``: when by then it had discarded less than one
    frame, in one resynchronisation, and lost no frame (none dropped, corrupt or malformed), those
    bytes were the tail of a frame the device sent before the port was open, not data of the run.
    """
    from bacal_accel.frame1 import FRAME_SIZE

    discarded = int(first.get('bytes_discarded', 0))
    lost = ('frames_dropped', 'frames_corrupt', 'frames_malformed', 'seq_gaps')
    clean = all(int(first.get(k, 0)) == 0 for k in lost)
    return discarded if clean and discarded < FRAME_SIZE and int(first.get('resyncs', 0)) <= 1 \
        else 0


def recorded_all(stream: dict[str, Any], published: int | None) -> bool:
    """Return True when the recording holds every message a driver counted as published.

    The driver's counter comes from its last diagnostics; the messages the recorder logged up
    to that diagnostics may differ from it by the few published while it was on its way.
    """
    if published is None or stream.get('count_to_last_diagnostics') is None:
        return False
    return (stream['count'] >= published
            and abs(stream['count_to_last_diagnostics'] - published) <= SLACK_MESSAGES)


def verdicts(fig: dict[str, Any]) -> dict[str, bool]:
    """Return each check of the soak and whether it passed."""
    rec, acc = fig['recording'], fig['losses']
    return {
        'simulated run >= 10 h': fig['simulated_h'] >= 10.0,
        'memory and descriptors flat in every process': all(
            p['flat'] for p in fig['processes'].values()),
        'every process of the graph sampled': set(fig['expected_processes'])
        <= {p.split('#')[0] for p in fig['processes']},
        'no data lost by the drivers or the ptys': all(v == 0 for v in acc.values()),
        'no dwell rejected': fig['dwells']['rejected'] == 0,
        'recording read fully (no warning, no lost byte)': (
            not rec['warnings'] and rec['lost_bytes'] == 0),
        'recorded counts = metadata.yaml = info --json': (
            rec['counts'] == rec['metadata_counts'] == rec['info_counts']),
        'every window the driver published recorded': recorded_all(
            fig['streams']['specific_force'], fig['accel']['windows_published']),
        'every table reading the driver published recorded': recorded_all(
            fig['streams']['angle'], fig['turntable']['readings']),
        'windows recorded = span of the windows x device rate / window': (
            abs(fig['accel']['windows_expected'] - fig['streams']['specific_force']['count'])
            <= max(5, 1e-4 * fig['accel']['windows_expected'])),
        'calibration accepted (demo exit status 0)': (
            fig['demo_returncode'] == 0
            and (fig['acceptance'] or {}).get('status') == 'accepted'),
        'replay accepted and equal to the live calibration (1e-9)': (
            fig['replay']['returncode'] == 0 and fig['replay'].get('same_parameters', False)
            and fig['replay'].get('max_rel_difference', 1.0) <= 1e-9
            and fig['replay'].get('max_abs_difference_C', 1.0) <= 1e-9),
    }


def markdown(fig: dict[str, Any]) -> str:
    """Return the Markdown of the results."""
    lines = [
        f'Scenario `{fig["scenario"]}` at speed {fig["speed"]:g} with `nice -n '
        f'{fig["niceness"]}`: {fig["simulated_h"]:.2f} h of simulated time (the recording\'s '
        f'span) in {fig["wall_s"] / 60:.1f} min of wall time (plan complete after '
        f'{fig["plan_wall_s"] / 60:.1f} min); load average {fig["load_before"]} before, '
        f'{fig["load_after"]} after (the machine is shared). Samples every '
        f'{fig["interval_s"]:g} s wall ({fig["interval_s"] * fig["speed"] / 60:.1f} min '
        'simulated).', '',
        '## Checks', '', '| check | result |', '|---|---|']
    lines += [f'| {k} | {"pass" if v else "**FAIL**"} |' for k, v in fig['verdicts'].items()]
    lines += [
        '', '## Resident memory and descriptors per process', '',
        f'Slope: least squares over simulated hours {fig["fit_from_h"]:.2f} h → end of the plan '
        f'(the start-up, the later of {fig["warmup_h"]:g} h and the first estimate at '
        f'{fig["first_estimate_h"]:.2f} h, and the final estimate and shutdown excluded), in MB '
        'per simulated hour. '
        f'Flat: under {FLAT_MB_PER_10H:g} MB over 10 h and no more descriptors at the end than at '
        'the start of the fit. Start: first sample; fit start: first sample of the fit; end: '
        'last sample of the fit; max: whole life (the final estimate included).', '',
        '| process | samples | RSS start / fit start / end / max, MB | RSS slope, MB/h | '
        'fds start / fit start / end / max | fd slope, /h | threads start / end | flat |',
        '|---|---|---|---|---|---|---|---|']
    for name, p in fig['processes'].items():
        r, f, th = p['rss_mb'], p['fds'], p['threads']
        lines.append(
            f'| {name} | {p["samples"]} | {r["start"]} / {r["at_fit_start"]} / {r["end"]} / '
            f'{r["max"]} | {p["rss_slope_mb_per_h"]:+.3f} | {f["start"]} / {f["at_fit_start"]} '
            f'/ {f["end"]} / {f["max"]} | {p["fds_slope_per_h"]:+.3f} | {th["start"]} / '
            f'{th["end"]} | {"yes" if p["flat"] else "**no**"} |')
    acc, tt, st = fig['accel'], fig['turntable'], fig['streams']
    lines += [
        '', '## Data: drops and counts', '',
        '| stream | figure | value |', '|---|---|---|',
        f'| accelerometer | frames received | {acc["frames_ok"]} |',
        '| accelerometer | windows published / dropped for a status bit / expected (span of the '
        f'windows × device rate / window) | {acc["windows_published"]} / '
        f'{acc["windows_dropped_status"]} / {acc["windows_expected"]} |',
        f'| accelerometer | windows recorded (up to the last diagnostics / all) | '
        f'{st["specific_force"]["count_to_last_diagnostics"]} / {st["specific_force"]["count"]} |',
        f'| accelerometer | window rate first / second half of the run, Hz | '
        f'{st["specific_force"]["rate_first_half_hz"]:.4f} / '
        f'{st["specific_force"]["rate_second_half_hz"]:.4f} |',
        f'| turntable | readings published / recorded (up to the last diagnostics / all) | '
        f'{tt["readings"]} / {st["angle"]["count_to_last_diagnostics"]} / '
        f'{st["angle"]["count"]} |',
        f'| turntable | reading rate first / second half, Hz of simulated time (poll_rate_hz '
        f'{tt["poll_rate_hz"]:g}) | {st["angle"]["rate_first_half_hz"]:.3f} / '
        f'{st["angle"]["rate_second_half_hz"]:.3f} |',
        f'| turntable | largest gap between readings, simulated s | '
        f'{st["angle"]["largest_gap_s"]:.2f} |',
        f'| estimator | dwells accepted / rejected / planned | {fig["dwells"]["accepted"]} / '
        f'{fig["dwells"]["rejected"]} / {fig["dwells"]["planned"]} |',
        '| accelerometer | bytes discarded at the port opening (the tail of a frame sent before '
        f'it opened; not a loss, taken off `bytes_discarded` below) | '
        f'{fig["accel_bytes_discarded_at_open"]} |',
    ]
    lines += [f'| losses | {k} | {v} |' for k, v in fig['losses'].items()]
    rec, rp = fig['recording'], fig['replay']
    lines += [
        '', '## Recording, replay, acceptance', '',
        f'Recording: {sum(rec["counts"].values())} messages on {len(rec["counts"])} topics, '
        f'{rec["size_bytes"] / 1e6:.1f} MB in {", ".join(rec["files"])}; read and decoded in '
        f'full in {rec["read_wall_s"]:.0f} s, warnings {rec["warnings"] or "none"}, lost bytes '
        f'{rec["lost_bytes"]}. Replay: exit status {rp["returncode"]} in {rp["wall_s"]:.0f} s, '
        f'largest relative difference of a value or σ from the live calibration '
        f'{rp.get("max_rel_difference", math.nan):.2g}, of C_stand_block '
        f'{rp.get("max_abs_difference_C", math.nan):.2g}. Demo exit status '
        f'{fig["demo_returncode"]}; acceptance {fig["acceptance"]}.', '',
        '| topic | messages |', '|---|---|']
    lines += [f'| {t} | {n} |' for t, n in sorted(rec['counts'].items())]
    return '\n'.join(lines) + '\n'


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--scenario', type=Path, default=DEFAULT_SCENARIO,
                        help='scenario YAML (default bench/soak_scenario.yaml)')
    parser.add_argument('--speed', type=float, default=30.0,
                        help='simulated seconds per wall second (default 30)')
    parser.add_argument('--warmup-h', type=float, default=WARMUP_H,
                        help=f'simulated hours left out of the slope at the start (default '
                             f'{WARMUP_H:g})')
    parser.add_argument('--interval', type=float, default=3.0,
                        help='wall seconds between samples (default 3)')
    parser.add_argument('--timeout', type=float, default=3600.0,
                        help="the demo's --timeout, wall s (default 3600)")
    parser.add_argument('--output', type=Path, default=None,
                        help='keep the run here (default a temporary directory)')
    parser.add_argument('--results', type=Path, default=None,
                        help='write soak.md and soak.json here (default bench/)')
    args = parser.parse_args(argv)
    for name in ('speed', 'interval', 'timeout'):
        value = getattr(args, name)
        if not (math.isfinite(value) and value > 0):
            parser.error(f'--{name} must be > 0, got {value:g}')
    if not (math.isfinite(args.warmup_h) and args.warmup_h >= 0):
        parser.error(f'--warmup-h must be >= 0, got {args.warmup_h:g}')
    if not args.scenario.is_file():
        parser.error(f'--scenario {args.scenario} is not a file')
    args.scenario = args.scenario.resolve()
    with tempfile.TemporaryDirectory(prefix='soak-') as tmp:
        out = (args.output or Path(tmp)).resolve()
        out.mkdir(parents=True, exist_ok=True)
        figures = soak(args, out)
    write_results('soak', figures, markdown(figures), out_dir=args.results,
                  title='Soak: a 10-hour run at high speed')
    failed = [k for k, v in figures['verdicts'].items() if not v]
    for k in failed:
        print(f'soak: FAILED: {k}', file=sys.stderr)
    return 1 if failed else 0


def soak(args: argparse.Namespace, out: Path) -> dict[str, Any]:
    """Run the soak in ``out``; return the figures."""
    import yaml

    from bacal_core.run import topics
    from bacal_core.run.plan import Plan
    from bacal_sim.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    load_before = Path('/proc/loadavg').read_text().split()[0]
    demo = run_demo(args, out)
    load_after = Path('/proc/loadavg').read_text().split()[0]
    run = out / 'run'
    if demo['t_sim0'] is None:
        raise SystemExit(f'soak: the virtual stand never ran; demo stderr:\n'
                         f'{demo["stderr"][-3000:]}')
    t0 = time.monotonic()
    rec = read_recording(run / 'recording')
    rec['read_wall_s'] = time.monotonic() - t0
    # the stand stamps its diagnostics with the wall clock and reports its simulated time:
    # where simulated time started on the wall clock, and the /clock value it started from
    clock = rec['stand_clock']
    t_sim0 = (median([w - sim / args.speed for w, sim, _ in clock]) if clock
              else demo['t_sim0'])
    epoch = median([log - sim for _, sim, log in clock]) if clock else math.nan
    t_plan = demo['t_plan'] or demo['t_end']
    plan_h = (t_plan - t_sim0) * args.speed / 3600.0
    # the recording's log time is simulated time, `epoch` ahead of the stand's sim_time_s
    first_estimate_h = (rec['first_estimate_log_s'] - epoch) / 3600.0
    fit_from_h = (max(args.warmup_h, first_estimate_h) if math.isfinite(first_estimate_h)
                  else args.warmup_h)
    processes = summarise(demo['samples'], t_sim0, args.speed, fit_from_h, plan_h)
    for p in processes.values():
        p['flat'] = is_flat(p)
    drops = loss_events(rec['accel_losses'], epoch, t_sim0, args.speed, demo['loads'])
    rec['info_counts'] = info_json(run / 'recording')
    diag = rec['diagnostics']
    accel, table = diag.get('accel_driver', {}), diag.get('turntable_driver', {})
    recorder = diag.get('bacal_recorder', {})
    sf = stream_figures(rec['stamps'][topics.SPECIFIC_FORCE], rec['logged'][topics.SPECIFIC_FORCE],
                        rec['diag_time'].get('accel_driver'))
    angle = stream_figures(rec['stamps'][topics.ANGLE], rec['logged'][topics.ANGLE],
                           rec['diag_time'].get('turntable_driver'))
    driver_params = yaml.safe_load((REPO / 'ros2_ws/src/bacal_accel/config/accel.yaml')
                                   .read_text())['accel_driver']['ros__parameters']
    table_params = yaml.safe_load((REPO / 'ros2_ws/src/bacal_turntable/config/turntable.yaml')
                                  .read_text())['turntable_driver']['ros__parameters']
    # windows the device's frames fill over the recorded span of windows (its clock runs
    # clock_ppm fast against simulated time)
    window_frames = round(driver_params['window_s'] * driver_params['sample_rate_hz'])
    accel_fig = {k: accel.get(k) for k in (
        'frames_ok', 'windows_published', 'windows_dropped_status', *ACCEL_LOSSES)}
    accel_fig['windows_expected'] = 1 + round(
        sf.get('span_h', 0.0) * 3600.0 * scenario.accel.rate_hz
        * (1.0 + scenario.accel.clock_ppm * 1e-6) / window_frames)
    losses = {f'accel_driver.{k}': accel.get(k, -1) for k in ACCEL_LOSSES}
    at_open = opened_mid_frame(rec['accel_first_diagnostics'] or {})
    losses['accel_driver.bytes_discarded'] -= at_open
    losses.update({f'turntable_driver.{k}': table.get(k, -1) for k in TURNTABLE_LOSSES})
    losses.update({f'turntable_driver.{k}': v for k, v in table.items()
                   if k.startswith('errors_')})
    in_run = rec['stand_bytes_dropped_in_run']
    losses['virtual_stand.bytes_dropped_after_the_first_window'] = -1 if in_run is None else in_run
    losses['bacal_recorder.dropped_before_clock'] = recorder.get('dropped_before_clock', -1)
    status = rec['status'] or {}
    plan_cfg = scenario.plan
    planned = len(Plan.build(plan_cfg.name, plan_cfg.step_deg, plan_cfg.half_range_deg)
                  .positions) if plan_cfg else None
    figures: dict[str, Any] = {
        'scenario': str(args.scenario.relative_to(REPO) if args.scenario.is_relative_to(REPO)
                        else args.scenario),
        'speed': args.speed, 'interval_s': args.interval, 'niceness': os.nice(0),
        'warmup_h': args.warmup_h, 'first_estimate_h': first_estimate_h,
        'fit_from_h': fit_from_h,
        'load_before': load_before, 'load_after': load_after,
        'wall_s': demo['t_end'] - demo['t_start'], 'plan_wall_s': t_plan - t_sim0,
        'plan_h': plan_h, 'simulated_h': rec['span_h'],
        'expected_processes': ['demo', 'virtual_stand', 'recorder', 'face', 'turntable_driver',
                               'accel_driver', 'estimator', 'stand_view'],
        'processes': processes,
        'accel_loss_events': drops,
        'series': series(demo['samples'], t_sim0, args.speed),
        'load_max': max((x for _, x in demo['loads']), default=None),
        'load_mean': (round(sum(x for _, x in demo['loads']) / len(demo['loads']), 2)
                      if demo['loads'] else None),
        'accel': accel_fig, 'accel_bytes_discarded_at_open': at_open,
        'turntable': {'readings': table.get('readings'),
                      'poll_rate_hz': table_params['poll_rate_hz']},
        'streams': {'specific_force': sf, 'angle': angle},
        'losses': losses,
        'dwells': {'accepted': status.get('dwells_accepted'),
                   'rejected': status.get('dwells_rejected'), 'planned': planned,
                   'warnings': status.get('warnings')},
        'recording': {k: rec[k] for k in ('counts', 'metadata_counts', 'info_counts',
                                          'warnings', 'lost_bytes', 'files', 'size_bytes',
                                          'span_h', 'read_wall_s')},
        'demo_returncode': demo['returncode'],
        'demo_stderr_tail': demo['stderr'].strip().splitlines()[-5:],
        'acceptance': acceptance(run / 'calibration.yaml'),
        'replay': replay(run, out / 'replay.yaml'),
        'diagnostics': diag,
    }
    figures['verdicts'] = verdicts(figures)
    return plain(figures)


def plain(value: Any) -> Any:
    """Return ``value`` with numpy scalars and tuples turned into JSON's own types."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if hasattr(value, 'item') and callable(value.item):
        return value.item()
    return value


if __name__ == '__main__':
    sys.exit(main())
