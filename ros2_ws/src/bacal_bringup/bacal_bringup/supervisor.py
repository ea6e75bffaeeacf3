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
import os
from pathlib import Path
import signal
import subprocess
import time
from typing import IO, Iterable, Mapping

from bacal_ros.host import DomainLease, HostError, RUN_DOMAIN_IDS


PR_SET_PDEATHSIG = 1


def _interrupt_when_orphaned() -> None:
    """In the child before exec: get SIGINT if the supervisor dies (Linux), never leak."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGINT))
    except (OSError, AttributeError):
        pass


class SupervisorError(RuntimeError):
    """A child cannot be started, or a domain id cannot be chosen; the message says which."""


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
    except HostError as exc:
        raise SupervisorError(f'{exc}; set ROS_DOMAIN_ID to choose one') from None
    assert lease.domain_id is not None
    return lease.domain_id, lease
