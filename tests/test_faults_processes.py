"""System tests: process faults on the virtual stand (docs/reliability.md).

The recorder and the estimator are killed with SIGKILL in the middle of one short demo: the
supervisor restarts both, the recorder continues the recording with a new file, the estimator
takes its accepted dwells back from its journal, and the run completes. The figures the test
measures (restart times, messages lost in the recorder's gap, dwells the replay took from
their live records) are printed on the test's output for docs/reliability.md; the replay of the
recording ends like the live run with the same parameter values and σ.
"""

import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

import pytest
import yaml

from bacal_core.files.calfile import read_calibration
from bacal_core.recording.reader import Bag
from bacal_core.run import topics

sys.path.insert(0, str(Path(__file__).resolve().parent))
from run_checks import assert_calibrated  # noqa: E402, I100

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
SPEED = 20


def pid_of(executable: str, output_dir: Path) -> int:
    """Return the pid of the node ``executable`` whose ``output_dir`` parameter is given."""
    found = []
    for entry in Path('/proc').iterdir():
        try:
            argv = (entry / 'cmdline').read_bytes().decode(errors='replace').split('\0')
        except OSError:
            continue
        if any(a.endswith(f'output_dir:={output_dir}') for a in argv) and any(
                a.endswith(f'/{executable}') for a in argv[:2]):
            found.append(int(entry.name))
    assert len(found) == 1, f'{executable}: {found}'
    return found[0]


def accepted(out: Path) -> int:
    """Return how many dwells the estimator's log says were accepted so far."""
    log = out / 'logs' / 'estimator.log'
    return len(re.findall(r'dwell \d+ accepted', log.read_text())) if log.is_file() else 0


def wait(predicate, timeout: float, what: str, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert proc.poll() is None, f'the demo ended while waiting for {what}'
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(0.1)


def test_recorder_and_estimator_killed_mid_run_are_restarted_and_nothing_accepted_is_lost(
        tmp_path, ros_env):
    out = tmp_path / 'demo'
    env = dict(ros_env)
    env.pop('ROS_DOMAIN_ID')
    printed = tmp_path / 'stdout.txt'
    with open(printed, 'w') as sink:
        proc = subprocess.Popen([str(REPO / 'bacal'), 'demo', '--output', str(out), '--scenario',
                                 'short', '--speed', str(SPEED), '--timeout', '900'], env=env,
                                stdout=sink, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)
    figures: dict[str, float] = {}
    try:
        wait(lambda: accepted(out) >= 3, 400, 'three accepted dwells', proc)
        recorder = pid_of('recorder', out / 'recording')
        t_kill = time.monotonic()
        os.kill(recorder, signal.SIGKILL)
        wait(lambda: (out / 'recording' / 'recording_1.mcap').exists(), 60,
             'the restarted recorder', proc)
        figures['recorder_restart_s'] = time.monotonic() - t_kill

        before = accepted(out)
        wait(lambda: accepted(out) >= before + 2, 240, 'two more dwells', proc)
        estimator = pid_of('estimator', out)
        kept = accepted(out)
        t_kill = time.monotonic()
        os.kill(estimator, signal.SIGKILL)
        log = out / 'logs' / 'estimator.log'
        wait(lambda: 'resumed from' in log.read_text(), 60, 'the restarted estimator', proc)
        figures['estimator_restart_s'] = time.monotonic() - t_kill
        _, stderr = proc.communicate(timeout=900)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(30)
    stdout = printed.read_text()
    assert_calibrated(proc.returncode, out / 'calibration.yaml', stderr + stdout)
    for name in ('recorder', 'estimator'):
        assert re.search(rf'^warning: {name} exited with status -9; restarted \(1 of 3',
                         stdout, re.MULTILINE), stdout[-3000:]

    # the estimator took every dwell accepted before it died back
    resumed = re.search(r'resumed from \S+: (\d+) dwell records \((\d+) accepted\)',
                        log.read_text())
    assert resumed and int(resumed.group(2)) >= kept, log.read_text()[-3000:]
    live = read_calibration(out / 'calibration.yaml')
    figures['dwells_used'] = live.sections['provenance']['dwells_used']

    # one recording of two files, metadata.yaml covering both; the first ends without a footer
    info = yaml.safe_load((out / 'recording' / 'metadata.yaml').read_text())
    info = info['rosbag2_bagfile_information']
    assert info['relative_file_paths'] == ['recording_0.mcap', 'recording_1.mcap']
    assert info['custom_data']['recorder_restarts'] == '1'
    with Bag(out / 'recording') as bag:
        stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
                  for _, _, m in bag.messages([topics.ANGLE])]
        windows = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
                   for _, _, m in bag.messages([topics.SPECIFIC_FORCE])]
        counted = bag.topics
        assert any('ends without a footer' in w for w in bag.warnings), bag.warnings
        figures['lost_tail_bytes'] = bag.lost_bytes
    assert sum(f['message_count'] for f in info['files']) == info['message_count']
    assert info['message_count'] == sum(t.message_count for t in counted.values())
    for name, series in (('angle', stamps), ('windows', windows)):
        steps = sorted(b - a for a, b in zip(series, series[1:]))
        period = steps[len(steps) // 2]
        gap = steps[-1]
        figures[f'{name}_gap_s'] = gap
        figures[f'{name}_lost'] = round(gap / period) - 1
    # both restarts happened with the table data flowing: the gap is bounded by the restart
    assert figures['angle_gap_s'] < 3 * SPEED * figures['recorder_restart_s'] + 5

    # The data published while no recorder ran are not in the recording; the dwell records are
    # a transient-local history, so the restarted recorder heard every one again (duplicates).
    with Bag(out / 'recording') as bag:
        records = [yaml.safe_load(m.data) for _, _, m in bag.messages([topics.DWELLS])]
    indices = {r['index'] for r in records}
    assert indices == set(range(max(indices) + 1)), sorted(indices)
    figures['dwell_records_repeated'] = len(records) - len(indices)
    # The replay re-makes every dwell it has the data of and takes a dwell the gap cut from its
    # live record, saying so: it ends like the live run with the same numbers.
    replayed = tmp_path / 'replayed.yaml'
    replay = subprocess.run([str(REPO / 'bacal'), 'replay', str(out / 'recording'), '--output',
                             str(replayed)], env=ros_env, capture_output=True, text=True,
                            timeout=300)
    print(f'replay: status {replay.returncode}: {replay.stderr.strip()[-900:]}')
    gap_lines = re.findall(r'^replay: dwell (\d+): the recording has a gap \(recorder '
                           r'restarted 1×\) from [\d.]+ to [\d.]+ s; the live dwell record is '
                           r'used$', replay.stderr, re.MULTILINE)
    figures['dwells_from_live_records'] = len(gap_lines)
    print('figures:', {k: round(v, 3) for k, v in figures.items()})
    assert replay.returncode == proc.returncode, replay.stderr
    other = read_calibration(replayed)
    used = other.sections['provenance'].get('live_dwell_records_used', [])
    assert [str(u['dwell']) for u in used] == gap_lines
    assert set(other.names) == set(live.names)
    # the same numbers to 9 digits, as in test_live_vs_replay: a re-made dwell agrees with its
    # live record to 1e-12 (replay's own check), not always bit for bit
    for name in live.names:
        for mine, theirs in ((other.values, live.values), (other.sigmas, live.sigmas)):
            assert mine[name] == pytest.approx(theirs[name], rel=1e-9, abs=1e-15,
                                               nan_ok=True), name


def limited_output(tmp_path: Path, size_kib: int) -> tuple[Path, list[str]]:
    """Return a small output folder and the prefix of the command that writes into it.

    The folder is a ``size_kib`` tmpfs when mounting is permitted (prefix empty), else a plain
    folder with ``prlimit --fsize`` limiting each file; the test is skipped when neither works.
    """
    folder = tmp_path / 'small'
    folder.mkdir()
    mounted = subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={size_kib}k', 'tmpfs',
                              str(folder)], capture_output=True, text=True)
    if mounted.returncode == 0:
        return folder, []
    if subprocess.run(['prlimit', '--fsize=1000000', 'true'], capture_output=True).returncode:
        pytest.skip(f'neither a tmpfs mount ({mounted.stderr.strip()}) nor prlimit --fsize '
                    'is possible here')
    return folder, ['prlimit', f'--fsize={size_kib * 1024}']


def test_a_full_disk_stops_the_run_with_status_6_and_the_recording_stays_readable(tmp_path,
                                                                                  ros_env):
    folder, prefix = limited_output(tmp_path, 256)
    out = folder / 'run'
    env = dict(ros_env)
    env.pop('ROS_DOMAIN_ID')
    try:
        run = subprocess.run([*prefix, str(REPO / 'bacal'), 'demo', '--output', str(out),
                              '--scenario', 'short', '--speed', str(SPEED), '--timeout', '600'],
                             env=env, capture_output=True, text=True, timeout=700)
        lines = run.stderr.strip().splitlines()
        assert run.returncode == 6, run.stderr[-3000:] + run.stdout[-2000:]
        assert re.fullmatch(rf'demo: .*{re.escape(str(out))}/recording/recording_0\.mcap: no '
                            r'room left \(.+; \d+ bytes free on its file system\); the '
                            r'recording is kept up to its last flushed chunk.*', lines[-1]), lines
        assert 'Traceback' not in run.stderr
        info = subprocess.run([str(REPO / 'bacal'), 'info', str(out / 'recording')], env=ros_env,
                              capture_output=True, text=True, timeout=120)
        assert info.returncode == 0, info.stderr
        assert '/bacal/turntable/angle' in info.stdout
        replay = subprocess.run([str(REPO / 'bacal'), 'replay', str(out / 'recording'),
                                 '--output', str(tmp_path / 'replayed.yaml')], env=ros_env,
                                capture_output=True, text=True, timeout=180)
        # a partial run: estimated (0, 5) or refused as incomplete (4), never a crash
        assert replay.returncode in (0, 4, 5), replay.stderr
        assert 'Traceback' not in replay.stderr
        print(f'disk full: {lines[-1]}; info ok; replay status {replay.returncode}: '
              f'{replay.stderr.strip().splitlines()[-1]}')
    finally:
        if not prefix:
            subprocess.run(['umount', '-l', str(folder)], capture_output=True)
