"""The pytest plugin of the bacal tests that start ROS processes.

Each package's ``test/conftest.py`` (and the repository-root ``conftest.py`` for ``./bacal
test``) registers it with ``pytest_plugins = ['bacal_ros.testing']``, so ``colcon test`` runs
the package tests in a workspace that holds nothing but the packages. ROS tests run installed
executables as separate processes, each test on a ROS_DOMAIN_ID of its own (a
:class:`~bacal_ros.host.DomainLease` from ``TEST_DOMAIN_IDS``, so concurrent test runs and demos
on one machine never share a domain) with discovery restricted to localhost.
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any, Callable, Generator, Iterator

import pytest

from bacal_ros.host import DomainLease, installed_executable, TEST_DOMAIN_IDS

MARKERS = {
    'slow': 'long statistical or end-to-end tests (CI still runs them)',
    'ros': 'tests that start ROS 2 processes',
}


def pytest_configure(config: pytest.Config) -> None:
    """Declare the markers of the bacal tests (``--strict-markers`` accepts them)."""
    for name, meaning in MARKERS.items():
        config.addinivalue_line('markers', f'{name}: {meaning}')


@pytest.fixture
def ros_domain_id() -> Iterator[int]:
    """Hold a ROS_DOMAIN_ID that no other test (or run) on this machine uses meanwhile."""
    with DomainLease(TEST_DOMAIN_IDS, start=os.getpid()) as lease:
        assert lease.domain_id is not None
        yield lease.domain_id


@pytest.fixture
def ros_env(ros_domain_id: int) -> dict[str, str]:
    """Environment for ROS processes of one test: own domain, localhost discovery."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(ros_domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    return env


class Processes:
    """Start processes for one test and stop every one of them when the test ends."""

    def __init__(self, env: dict[str, str], log_dir: Path) -> None:
        self.env = env
        self.log_dir = log_dir
        self.procs: list[tuple[str, subprocess.Popen]] = []

    def start(self, name: str, argv: list[str], **kwargs: Any) -> subprocess.Popen:
        """Start ``argv`` in a session of its own, output to ``<log_dir>/<name>.log``."""
        log = open(self.log_dir / f'{name}.log', 'wb')
        proc = subprocess.Popen(argv, env=kwargs.pop('env', self.env), stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True, **kwargs)
        self.procs.append((name, proc))
        return proc

    def run(self, name: str, argv: list[str], timeout: float = 60.0,
            **kwargs: Any) -> subprocess.CompletedProcess:
        """Run ``argv`` to completion (``timeout`` in s) and capture its output as text."""
        return subprocess.run(argv, env=kwargs.pop('env', self.env), capture_output=True,
                              text=True, timeout=timeout, **kwargs)

    def log(self, name: str) -> str:
        """Return the output so far of the process started as ``name``."""
        path = self.log_dir / f'{name}.log'
        return path.read_text(errors='replace') if path.exists() else ''

    def stop(self, proc: subprocess.Popen, timeout: float = 10.0) -> int:
        """SIGINT the process group, SIGKILL after ``timeout`` s; return the exit status."""
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        return proc.returncode

    def stop_all(self) -> None:
        """Stop every process, the last started first."""
        for _, proc in reversed(self.procs):
            self.stop(proc)


@pytest.fixture
def processes(ros_env: dict[str, str], tmp_path: Path,
              request: pytest.FixtureRequest) -> Iterator[Processes]:
    """Start processes for the test; print their output when the test fails."""
    group = Processes(ros_env, tmp_path)
    yield group
    group.stop_all()
    failed = getattr(request.node, 'rep_call', None)
    if failed is not None and failed.failed:
        for name, _ in group.procs:
            sys.stderr.write(f'\n----- {name} -----\n{group.log(name)[-4000:]}')


@pytest.hookimpl(tryfirst=True, hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item,
                              call: pytest.CallInfo) -> Generator[None, Any, None]:
    """Keep each phase's report on the item (``rep_setup``, ``rep_call``) for the fixtures."""
    outcome = yield
    report = outcome.get_result()
    setattr(item, f'rep_{report.when}', report)


def poll(predicate: Callable[[], Any], timeout: float, interval: float = 0.05,
         what: str = 'condition') -> Any:
    """Poll ``predicate`` until it returns a truthy value; fail the test after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            pytest.fail(f'timed out after {timeout:g} s waiting for {what}')
        time.sleep(interval)


@pytest.fixture
def wait_for() -> Callable[..., Any]:
    """Give the test a poller that fails the test on time-out."""
    return poll


@pytest.fixture
def executable() -> Callable[[str, str], Path]:
    """Give the test the ament-index lookup of installed executables (as ``ros2 run``)."""
    return installed_executable
