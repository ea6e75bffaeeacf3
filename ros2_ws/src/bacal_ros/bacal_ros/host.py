"""What the bacal processes on one machine share: leased ROS domain ids, installed executables.

Runs (``bacal run``, ``bacal demo``) and the test fixtures (``bacal_ros.testing``) each lease a
ROS_DOMAIN_ID from their own range through a lock file, so concurrent runs and test sessions on
one machine never share a domain. Executables are found where ``ros2 run`` finds them.

Pure apart from the ament index, which :func:`installed_executable` imports when called.
"""

import fcntl
import os
from pathlib import Path
import tempfile
from typing import IO, Sequence

#: Lock files of leased domain ids, ``<id>.lock``; shared by the test fixtures and the runs.
DOMAIN_LOCK_DIR = Path(tempfile.gettempdir()) / 'bacal-ros-domains'
#: Domain ids the runs (``bacal run``, ``bacal demo``) lease.
RUN_DOMAIN_IDS = range(101, 200)
#: Domain ids the test fixtures lease.
TEST_DOMAIN_IDS = range(1, 101)


class HostError(RuntimeError):
    """No domain id is free, or an executable is not installed; the message says which."""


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

    Raises
    ------
    HostError
        When every candidate is held.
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
        raise HostError(f'every candidate ROS_DOMAIN_ID ({_describe(candidates)}) is held by '
                        'another run or test')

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


def installed_executable(package: str, executable: str) -> Path:
    """Return where ``ros2 run package executable`` finds the executable (ament index).

    Raises
    ------
    HostError
        When the package or the executable is not installed.
    """
    from ament_index_python.packages import get_package_prefix, PackageNotFoundError
    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError:
        raise HostError(f'package {package} is not installed; run ./bacal build') from None
    path = prefix / 'lib' / package / executable
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise HostError(f'{package}/{executable} is not installed at {path}; run ./bacal build')
    return path
