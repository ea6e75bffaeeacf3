"""Tests of the process supervisor: logs, stop order, time-outs, domain ids (no ROS)."""

import os
import sys
import time

import pytest

from bacal_bringup.supervisor import choose_domain_id, Supervisor, SupervisorError
from bacal_ros.host import DomainLease, HostError, installed_executable

# A child that records when SIGINT reached it and exits ``delay`` seconds later.
CHILD = r"""
import signal, sys, time
name, record, delay = sys.argv[1], sys.argv[2], float(sys.argv[3])
def stop(*_):
    with open(record, 'a') as f:
        f.write(f'{name} {time.monotonic():.6f}\n')
    time.sleep(delay)
    sys.exit(0)
signal.signal(signal.SIGINT, stop)
print(f'{name} ready', flush=True)
while True:
    time.sleep(0.05)
"""


def start(sup: Supervisor, name: str, record, rank: int, delay: float = 0.0):
    child = sup.start(name, [sys.executable, '-c', CHILD, name, str(record), str(delay)], rank)
    deadline = time.monotonic() + 10
    while f'{name} ready' not in (sup.log_dir / f'{name}.log').read_text():
        assert time.monotonic() < deadline, f'{name} did not start'
        time.sleep(0.02)
    return child


def test_recorder_rank_stops_after_every_other_child(tmp_path):
    sup = Supervisor(tmp_path / 'logs', dict(os.environ))
    record = tmp_path / 'order.txt'
    start(sup, 'recorder', record, rank=1)
    start(sup, 'estimator', record, rank=0, delay=0.3)
    start(sup, 'sim', record, rank=0)
    codes = sup.stop(timeout=5)
    assert codes == {'recorder': 0, 'estimator': 0, 'sim': 0}
    stops = dict(line.split() for line in record.read_text().splitlines())
    assert float(stops['recorder']) > float(stops['estimator']) + 0.25
    assert (tmp_path / 'logs' / 'sim.log').read_text() == 'sim ready\n'


def test_a_child_that_ignores_sigint_is_killed_after_the_timeout(tmp_path):
    sup = Supervisor(tmp_path, dict(os.environ))
    child = sup.start('stubborn', [sys.executable, '-c',
                                   'import signal, time\n'
                                   'signal.signal(signal.SIGINT, signal.SIG_IGN)\n'
                                   'print("up", flush=True)\n'
                                   'time.sleep(60)\n'])
    while 'up' not in (tmp_path / 'stubborn.log').read_text():
        time.sleep(0.02)
    t0 = time.monotonic()
    assert sup.stop(timeout=0.5) == {'stubborn': -9}
    assert time.monotonic() - t0 < 5
    assert child.returncode == -9


def test_exited_lists_children_that_died_on_their_own(tmp_path):
    sup = Supervisor(tmp_path, dict(os.environ))
    sup.start('crash', [sys.executable, '-c', 'raise SystemExit(3)'])
    sup.start('ok', [sys.executable, '-c', 'import time; time.sleep(30)'])
    deadline = time.monotonic() + 10
    while not sup.exited():
        assert time.monotonic() < deadline
        time.sleep(0.02)
    assert [(c.name, c.returncode) for c in sup.exited()] == [('crash', 3)]
    sup.stop(timeout=2)
    assert sup.exited() == []


def test_a_missing_executable_is_a_clear_error(tmp_path):
    sup = Supervisor(tmp_path, dict(os.environ))
    with pytest.raises(SupervisorError, match=r'cannot start turntable \(/nonexistent/x\)'):
        sup.start('turntable', ['/nonexistent/x'])


def test_a_name_is_used_once(tmp_path):
    sup = Supervisor(tmp_path, dict(os.environ))
    sup.start('a', [sys.executable, '-c', 'pass'])
    with pytest.raises(SupervisorError, match=r"a child named 'a' is already running"):
        sup.start('a', [sys.executable, '-c', 'pass'])
    sup.stop(timeout=2)


def test_domain_id_from_the_environment_is_respected():
    assert choose_domain_id({'ROS_DOMAIN_ID': '42'}) == (42, None)


def test_domain_id_out_of_range_is_rejected():
    with pytest.raises(SupervisorError, match=r'ROS_DOMAIN_ID=300 is outside 0..232'):
        choose_domain_id({'ROS_DOMAIN_ID': '300'})


def test_domain_id_not_a_number_is_rejected():
    with pytest.raises(SupervisorError, match=r"ROS_DOMAIN_ID='abc' is not an integer"):
        choose_domain_id({'ROS_DOMAIN_ID': 'abc'})


def test_leased_domain_ids_are_exclusive():
    first, lease = choose_domain_id({})
    assert lease is not None and 101 <= first <= 199
    second = DomainLease()
    try:
        assert second.domain_id != first
    finally:
        second.release()
        lease.release()


def test_installed_executable_is_where_ros2_run_looks():
    path = installed_executable('bacal_bringup', 'demo')
    assert path.parts[-3:] == ('lib', 'bacal_bringup', 'demo')
    with pytest.raises(HostError, match=r'package no_such_pkg is not installed; '
                       r'run \./bacal build'):
        installed_executable('no_such_pkg', 'demo')
    with pytest.raises(HostError, match=r'bacal_bringup/no_such_exe is not installed at '
                       r'.*/lib/bacal_bringup/no_such_exe; run \./bacal build'):
        installed_executable('bacal_bringup', 'no_such_exe')


def test_children_are_interrupted_when_the_supervisor_is_killed(tmp_path):
    record = tmp_path / 'order.txt'
    script = (f'import sys, time\n'
              f'sys.path[:0] = {sys.path!r}\n'
              f'from bacal_bringup.supervisor import Supervisor\n'
              f'import os\n'
              f'sup = Supervisor({str(tmp_path / "logs")!r}, dict(os.environ))\n'
              f'sup.start("orphan", [sys.executable, "-c", {CHILD!r}, "orphan", '
              f'{str(record)!r}, "0"])\n'
              f'print("started", flush=True)\n'
              f'time.sleep(60)\n')
    import subprocess
    parent = subprocess.Popen([sys.executable, '-c', script], stdout=subprocess.PIPE, text=True)
    assert parent.stdout.readline() == 'started\n'
    log = tmp_path / 'logs' / 'orphan.log'
    deadline = time.monotonic() + 10
    while not (log.exists() and 'orphan ready' in log.read_text()):
        assert time.monotonic() < deadline
        time.sleep(0.02)
    parent.kill()
    parent.wait()
    while not (record.exists() and record.read_text()):
        assert time.monotonic() < deadline, 'the orphan did not get SIGINT'
        time.sleep(0.02)
    assert record.read_text().startswith('orphan ')


def test_restart_starts_the_restart_command_into_the_same_log_up_to_max_restarts(tmp_path):
    sup = Supervisor(tmp_path, dict(os.environ))
    die = [sys.executable, '-c', 'import sys; print("first", flush=True); sys.exit(9)']
    again = [sys.executable, '-c', 'import sys; print("again", flush=True); sys.exit(4)']
    child = sup.start('recorder', die, restart_argv=again, max_restarts=2)
    for expected in (9, 4):
        deadline = time.monotonic() + 10
        while not sup.exited():
            assert time.monotonic() < deadline
            time.sleep(0.02)
        assert child.returncode == expected
        assert child.restartable
        sup.restart(child)
    deadline = time.monotonic() + 10
    while not sup.exited():
        assert time.monotonic() < deadline
        time.sleep(0.02)
    assert not child.restartable and child.exit_codes == [9, 4]
    with pytest.raises(SupervisorError, match=r'recorder may not be restarted \(restarted 2 of '
                       r'2 times\)'):
        sup.restart(child)
    log = (tmp_path / 'recorder.log').read_text().splitlines()
    assert log == ['first', '--- recorder exited with status 9; restarted by the supervisor '
                   '(1 of 2) ---', 'again', '--- recorder exited with status 4; restarted by '
                   'the supervisor (2 of 2) ---', 'again']
    sup.stop(timeout=2)


def test_a_child_without_restart_command_is_not_restartable(tmp_path):
    sup = Supervisor(tmp_path, dict(os.environ))
    child = sup.start('accel', [sys.executable, '-c', 'raise SystemExit(3)'])
    child.process.wait(10)
    assert not child.restartable
    with pytest.raises(SupervisorError, match='accel may not be restarted'):
        sup.restart(child)
