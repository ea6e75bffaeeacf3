"""Start the processes of a run and stop them in order: the stand first, the recorder last.

Each child runs in its own session (process group), so a Ctrl-C at the terminal reaches only
the supervisor, which then forwards SIGINT group by group: every child of the lowest stop rank
first (estimator, drivers, virtual stand), waits for them with a time-out, then the next rank
(the recorder, so that it records everything the others published until the end and closes its
files). A child whose supervisor dies, even by SIGKILL, gets SIGINT from the kernel (Linux
PR_SET_PDEATHSIG), so nothing is left running. Stragglers get SIGKILL. Each child's output
goes to ``<log_dir>/<name>.log``.

A child started with a ``restart_argv`` (the recorder and the estimator: they pick up their
unfinished recording and their dwell journal) is started again with it by `restart` when it
exits on its own, at most ``max_restarts`` times; the others end the run when they die.

Pure: no rclpy; times are monotonic wall-clock seconds.
"""

import ctypes
from dataclasses import dataclass, field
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
    restart_argv: list[str] | None = None
    max_restarts: int = 0
    restarts: int = 0
    exit_codes: list[int] = field(default_factory=list)

    @property
    def restartable(self) -> bool:
        """Tell whether `Supervisor.restart` may start this child again."""
        return self.restart_argv is not None and self.restarts < self.max_restarts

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

    def start(self, name: str, argv: list[str], stop_rank: int = 0,
              restart_argv: list[str] | None = None, max_restarts: int = 3) -> Child:
        """Start ``argv`` as child ``name`` in its own session; output to ``<name>.log``.

        ``restart_argv``: the command `restart` starts when the child dies (None: never).
        """
        if any(c.name == name for c in self.children):
            raise SupervisorError(f'a child named {name!r} is already running')
        log_path = self.log_dir / f'{name}.log'
        log = open(log_path, 'ab')
        try:
            proc = self._popen(name, argv, log)
        except SupervisorError:
            log.close()
            raise
        child = Child(name, list(argv), stop_rank, proc, log_path, log,
                      restart_argv=None if restart_argv is None else list(restart_argv),
                      max_restarts=max_restarts if restart_argv is not None else 0)
        self.children.append(child)
        return child

    def _popen(self, name: str, argv: list[str], log: IO[bytes]) -> subprocess.Popen:
        try:
            return subprocess.Popen(argv, env=self.env, stdin=subprocess.DEVNULL, stdout=log,
                                    stderr=subprocess.STDOUT, start_new_session=True,
                                    preexec_fn=_interrupt_when_orphaned)
        except OSError as exc:
            raise SupervisorError(f'cannot start {name} ({argv[0]}): {exc.strerror}') from exc

    def restart(self, child: Child) -> None:
        """Start a child that exited on its own again, with its ``restart_argv``.

        Raises
        ------
        SupervisorError
            When the child may not be restarted (no ``restart_argv``, ``max_restarts`` used up)
            or cannot be started.
        """
        code = child.returncode
        if code is None:
            raise SupervisorError(f'{child.name} is still running')
        if not child.restartable or child.restart_argv is None:
            raise SupervisorError(f'{child.name} may not be restarted (restarted '
                                  f'{child.restarts} of {child.max_restarts} times)')
        # its process group may hold a forked straggler of the dead leader
        self._signal(child, signal.SIGKILL)
        child.exit_codes.append(code)
        child.log.write(f'--- {child.name} exited with status {code}; restarted by the '
                        f'supervisor ({child.restarts + 1} of {child.max_restarts}) ---\n'
                        .encode())
        child.log.flush()
        child.process = self._popen(child.name, child.restart_argv, child.log)
        child.restarts += 1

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
