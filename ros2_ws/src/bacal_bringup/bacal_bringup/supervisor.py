"""Start the processes of a run and stop them in order: the stand first, the recorder last.

Each child runs in its own session (process group), so a Ctrl-C at the terminal reaches only
the supervisor, which then forwards SIGINT group by group: every child of the lowest stop rank
first (estimator, drivers, virtual stand), waits for them with a time-out, then the next rank
(the recorder, so that it records everything the others published until the end and closes its
files). A child whose supervisor dies, even by SIGKILL, gets SIGINT from the kernel (Linux
PR_SET_PDEATHSIG), so nothing is left running. Stragglers get SIGKILL. Each child's output
goes to ``<log_dir>/<name>.log``.

Pure: no rclpy; times are monotonic wall-clock seconds.
"""

import ctypes
from dataclasses import dataclass
import fcntl
import os
from pathlib import Path
import signal
import subprocess
import tempfile
import time
from typing import IO, Iterable, Mapping, Sequence


PR_SET_PDEATHSIG = 1


def _interrupt_when_orphaned() -> None:
    """In the child before exec: get SIGINT if the supervisor dies (Linux), never leak."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGINT))
    except (OSError, AttributeError):
        pass


class SupervisorError(RuntimeError):
    """A child cannot be started, or a domain id cannot be chosen; the message says which."""


def installed_executable(package: str, executable: str) -> Path:
    """Return where ``ros2 run package executable`` finds the executable (ament index)."""
    from ament_index_python.packages import get_package_prefix, PackageNotFoundError
    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError:
        raise SupervisorError(f'package {package} is not installed; run ./bacal build') from None
    path = prefix / 'lib' / package / executable
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise SupervisorError(f'{package}/{executable} is not installed at {path}; '
                              'run ./bacal build')
    return path


@dataclass
class Child:
    """One supervised process."""

    name: str
    argv: list[str]
    stop_rank: int
    process: subprocess.Popen
    log_path: Path
    log: IO[bytes]
    stopping: bool = False

    @property
    def returncode(self) -> int | None:
        """Exit status (negative: killed by that signal), or None while it runs."""
        return self.process.poll()


class Supervisor:
    """Start children with their logs and stop them in rank order.

    Parameters
    ----------
    log_dir : Path
        Directory of the ``<name>.log`` files; created if absent.
    env : mapping
        Environment of every child (ROS_DOMAIN_ID, use_sim_time settings, ...).
    """

    def __init__(self, log_dir: Path, env: Mapping[str, str]) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = dict(env)
        self.children: list[Child] = []

    def start(self, name: str, argv: list[str], stop_rank: int = 0) -> Child:
        """Start ``argv`` as child ``name`` in its own session; output to ``<name>.log``."""
        if any(c.name == name for c in self.children):
            raise SupervisorError(f'a child named {name!r} is already running')
        log_path = self.log_dir / f'{name}.log'
        log = open(log_path, 'ab')
        try:
            proc = subprocess.Popen(argv, env=self.env, stdin=subprocess.DEVNULL, stdout=log,
                                    stderr=subprocess.STDOUT, start_new_session=True,
                                    preexec_fn=_interrupt_when_orphaned)
        except OSError as exc:
            log.close()
            raise SupervisorError(f'cannot start {name} ({argv[0]}): {exc.strerror}') from exc
        child = Child(name, list(argv), stop_rank, proc, log_path, log)
        self.children.append(child)
        return child

    def get(self, name: str) -> Child:
        """Return the child called ``name``."""
        for child in self.children:
            if child.name == name:
                return child
        raise SupervisorError(f'no child named {name!r}')

    def exited(self) -> list[Child]:
        """Children that ended although nobody asked them to stop."""
        return [c for c in self.children if not c.stopping and c.returncode is not None]

    def stop(self, names: Iterable[str] | None = None, timeout: float = 10.0) -> dict[str, int]:
        """Stop children (all if ``names`` is None) rank by rank; return name → exit status.

        Each rank gets SIGINT, then up to ``timeout`` seconds to exit, then SIGKILL.
        """
        chosen = [c for c in self.children if names is None or c.name in set(names)]
        for rank in sorted({c.stop_rank for c in chosen}):
            group = [c for c in chosen if c.stop_rank == rank]
            for child in group:
                child.stopping = True
                self._signal(child, signal.SIGINT)
            deadline = time.monotonic() + timeout
            for child in group:
                try:
                    child.process.wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    self._signal(child, signal.SIGKILL)
                    child.process.wait()
        for child in chosen:
            # The group may outlive its leader (a launcher that forked); end the rest too.
            self._signal(child, signal.SIGKILL)
            child.log.close()
        return {c.name: c.process.returncode for c in chosen}

    @staticmethod
    def _signal(child: Child, sig: int) -> None:
        try:
            os.killpg(child.process.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def log_tail(self, name: str, lines: int = 15) -> str:
        """Return the last ``lines`` lines of a child's log."""
        path = self.log_dir / f'{name}.log'
        if not path.is_file():
            return ''
        return '\n'.join(path.read_text(errors='replace').splitlines()[-lines:])


#: Lock files of leased domain ids, ``<id>.lock``; shared by the test fixtures and the runs.
DOMAIN_LOCK_DIR = Path(tempfile.gettempdir()) / 'bacal-ros-domains'
#: Domain ids the runs (``bacal run``, ``bacal demo``) lease; the test fixtures lease 1..100.
RUN_DOMAIN_IDS = range(101, 200)


class DomainLease:
    """A ROS_DOMAIN_ID held by a lock file, so concurrent demos and tests never share one.

    The lock files are ``DOMAIN_LOCK_DIR/<id>.lock``; the lease is also a context manager that
    releases the id on exit.

    Parameters
    ----------
    candidates : sequence of int
        Domain ids to try, in order from ``start``, wrapping around.
    start : int
        Index (modulo the number of candidates) of the first candidate tried, so that
        concurrent users spread over the candidates instead of racing for the first.
    """

    def __init__(self, candidates: Sequence[int] = RUN_DOMAIN_IDS, start: int = 0) -> None:
        self.handle: IO[str] | None = None
        self.domain_id: int | None = None
        DOMAIN_LOCK_DIR.mkdir(exist_ok=True)
        for i in range(len(candidates)):
            domain = candidates[(start + i) % len(candidates)]
            handle = open(DOMAIN_LOCK_DIR / f'{domain}.lock', 'w')
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                handle.close()
                continue
            self.handle, self.domain_id = handle, domain
            return
        raise SupervisorError(f'every candidate ROS_DOMAIN_ID ({_describe(candidates)}) is '
                              'held by another run or test')

    def release(self) -> None:
        """Give the domain id back."""
        if self.handle is not None:
            fcntl.flock(self.handle, fcntl.LOCK_UN)
            self.handle.close()
            self.handle = None

    def __enter__(self) -> 'DomainLease':
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _describe(candidates: Sequence[int]) -> str:
    """Name the candidate ids compactly: ``1..100`` for a range of step 1, else the list."""
    if isinstance(candidates, range) and candidates.step == 1 and len(candidates) > 1:
        return f'{candidates[0]}..{candidates[-1]}'
    return ', '.join(str(c) for c in candidates)


def choose_domain_id(env: Mapping[str, str]) -> tuple[int, DomainLease | None]:
    """Respect ROS_DOMAIN_ID if set (validated 0..232), else lease a free one (101..199)."""
    raw = env.get('ROS_DOMAIN_ID', '').strip()
    if raw:
        try:
            value = int(raw)
        except ValueError:
            raise SupervisorError(f'ROS_DOMAIN_ID={raw!r} is not an integer') from None
        if not 0 <= value <= 232:
            raise SupervisorError(f'ROS_DOMAIN_ID={value} is outside 0..232')
        return value, None
    try:
        lease = DomainLease(RUN_DOMAIN_IDS)
    except SupervisorError as exc:
        raise SupervisorError(f'{exc}; set ROS_DOMAIN_ID to choose one') from None
    assert lease.domain_id is not None
    return lease.domain_id, lease
