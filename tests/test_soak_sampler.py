"""The soak's sampler (bench/soak.py): it finds a node among the descendants and measures growth.

A stand-in node (a script installed as ``.../lib/bacal_fake/leaky``, started through a shell so
it is a grandchild) grows its resident memory and its open files on request; the sampler must
find it by its executable, skip the shell, and see each step. The slope and the flat verdict
are checked on those samples, placed on a simulated time axis.
"""

import os
from pathlib import Path
import subprocess
import sys
import textwrap

import pytest

sys.path.append(str(Path(__file__).resolve().parents[1] / 'bench'))
import soak  # noqa: E402, I100

STEP_MB = 24
STEP_FDS = 3

LEAKY = textwrap.dedent(f"""
    import sys
    held, files = [], []
    print('ready', flush=True)
    for line in sys.stdin:
        held.append(b'x' * ({STEP_MB} * 1024 * 1024))  # written, so resident
        files += [open(__file__) for _ in range({STEP_FDS})]
        print('grown', flush=True)
""")


@pytest.fixture
def leaky(tmp_path):
    script = tmp_path / 'install' / 'bacal_fake' / 'lib' / 'bacal_fake' / 'leaky'
    script.parent.mkdir(parents=True)
    script.write_text(LEAKY)
    # '; true' keeps the shell from exec-ing: the node is a grandchild of this process
    proc = subprocess.Popen(['sh', '-c', f'{sys.executable} {script}; true'],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert proc.stdin is not None and proc.stdout is not None
    assert proc.stdout.readline() == 'ready\n'  # started: its interpreter holds no extra file
    yield proc
    proc.stdin.close()
    proc.wait(10)


def grow(proc):
    proc.stdin.write('\n')
    proc.stdin.flush()
    assert proc.stdout.readline() == 'grown\n'


def test_node_name_is_the_installed_executable():
    python = '/work/.venv/bin/python'
    node = '/ws/install/bacal_sim/lib/bacal_sim/virtual_stand'
    assert soak.node_name([python, node, '--speed', '30']) == 'virtual_stand'
    assert soak.node_name([node]) == 'virtual_stand'
    assert soak.node_name(['bash', './bacal', 'demo']) is None
    assert soak.node_name([python, '/ws/.venv/bin/colcon', 'build']) is None
    assert soak.node_name([python, '/usr/lib/python3/foo/bar']) is None


def test_sampler_finds_the_grandchild_and_sees_it_grow(leaky):
    samples = []
    for step in range(4):
        if step:
            grow(leaky)
        found = soak.sample_tree(os.getpid(), t=float(step))
        assert [s.name for s in found] == ['leaky'], found  # the shell is not a node
        samples += found
    pid = samples[0].pid
    assert pid in soak.descendants(os.getpid()) and pid != leaky.pid
    assert [s.fds - samples[0].fds for s in samples] == [0, 3, 6, 9]
    rss = [s.rss_kb / 1024.0 for s in samples]
    assert all(STEP_MB - 2 <= b - a <= STEP_MB + 4 for a, b in zip(rss, rss[1:])), rss

    # one step per wall second at speed 3600: one step per simulated hour
    summary = soak.summarise(samples, t0=0.0, speed=3600.0, fit_from_h=0.0, fit_to_h=3.0)
    proc = summary['leaky']
    assert proc['pid'] == pid and proc['samples'] == proc['fit_samples'] == 4
    assert proc['rss_slope_mb_per_h'] == pytest.approx(STEP_MB, abs=3.0)
    assert proc['fds_slope_per_h'] == pytest.approx(STEP_FDS)
    assert proc['rss_mb']['max'] == proc['rss_mb']['end'] > proc['rss_mb']['start']
    # the fit interval selects samples by simulated time
    late = soak.summarise(samples, t0=0.0, speed=3600.0, fit_from_h=1.5, fit_to_h=3.0)['leaky']
    assert late['fit_samples'] == 2 and late['fds']['at_fit_start'] == samples[2].fds


def test_slope_and_flat_verdict():
    assert soak.slope([0.0, 1.0, 2.0, 3.0], [5.0, 7.0, 9.0, 11.0]) == pytest.approx(2.0)
    assert soak.slope([1.0, 1.0], [0.0, 5.0]) != soak.slope([1.0, 1.0], [0.0, 5.0])  # nan
    pid = 4242

    def run(rss_kb, fds):
        samples = [soak.Sample(float(i), 'node', pid, r, f, 4)
                   for i, (r, f) in enumerate(zip(rss_kb, fds))]
        return soak.summarise(samples, 0.0, 3600.0, 0.0, 100.0)['node']

    # allocator noise of ±1 MB around a constant: flat
    noisy = [100_000 + (1024 if i % 2 else -1024) for i in range(20)]
    assert soak.is_flat(run(noisy, [12] * 20))
    # 1 MB/h for 20 h: not flat; nor is one descriptor more at the end
    assert not soak.is_flat(run([100_000 + 1024 * i for i in range(20)], [12] * 20))
    assert not soak.is_flat(run(noisy, [12] * 19 + [13]))
    # too few samples to judge
    assert not soak.is_flat(run(noisy[:5], [12] * 5))


@pytest.mark.parametrize('first, expected', [
    ({'bytes_discarded': 2, 'resyncs': 1}, 2),
    ({'bytes_discarded': 2, 'resyncs': 1, 'frames_corrupt': 1}, 0),
    ({'bytes_discarded': 2, 'resyncs': 2}, 0),
    ({'bytes_discarded': 200, 'resyncs': 1}, 0),
    ({'bytes_discarded': 0, 'resyncs': 0}, 0),
    ({}, 0)])
def test_only_the_tail_of_one_frame_before_the_port_opened_is_not_a_loss(first, expected):
    assert soak.opened_mid_frame(first) == expected
