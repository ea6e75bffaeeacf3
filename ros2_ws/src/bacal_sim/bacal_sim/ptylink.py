"""Pseudo-terminal ports of the virtual devices, with a symlink at a known path.

The emulator holds the master side (non-blocking) and keeps one slave descriptor open itself, so
the link survives a driver that closes and reopens the port, and bytes written while nobody reads
stay in the tty buffer until it is full; after that writes are cut short and the rest is counted
as dropped, as a UART without flow control loses them. A stand simulated at N times real speed
fills that buffer N times faster, so the port may hold a backlog of its own in front of it
(``backlog_bytes``): with ``(N - 1)`` tty buffers of backlog a driver may stall as long (in device
time) as it could at real speed before bytes are lost. Closing the port (a fault, or the end of
the run) hangs the link up for the driver, loses the backlog and removes the symlink;
:meth:`PtyPort.create` makes a new pty and points the same symlink at it.
"""

import errno
import os
from pathlib import Path
import tty


class PtyPort:
    """One device end of a pseudo-terminal.

    Parameters
    ----------
    link : pathlib.Path or None
        Where to put a symlink to the slave device (the path drivers open), or None.
    backlog_bytes : int
        Bytes held in front of a full tty buffer before writes are dropped (0: none).
    """

    def __init__(self, link: Path | None = None, backlog_bytes: int = 0) -> None:
        if backlog_bytes < 0:
            raise ValueError(f'backlog_bytes must be >= 0, got {backlog_bytes!r}')
        self.link = link
        self.backlog_bytes = int(backlog_bytes)
        self._backlog = bytearray()
        self.master: int | None = None
        self._slave: int | None = None
        self.slave_name = ''
        self.bytes_written = 0
        self.bytes_dropped = 0
        self.bytes_read = 0
        self.opens = 0

    @property
    def is_open(self) -> bool:
        """Whether the pty exists (the link is up)."""
        return self.master is not None

    def fileno(self) -> int:
        """Return the master descriptor, for select()."""
        if self.master is None:
            raise OSError(errno.EBADF, 'pty port is closed')
        return self.master

    def create(self) -> str:
        """Create the pty (raw mode) and the symlink; return the slave device name."""
        if self.master is not None:
            return self.slave_name
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self.master, self._slave = master, slave
        self.slave_name = os.ttyname(slave)
        if self.link is not None:
            self.link.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.link.with_name(f'.{self.link.name}.{os.getpid()}.tmp')
            if tmp.is_symlink() or tmp.exists():
                tmp.unlink()
            os.symlink(self.slave_name, tmp)
            os.replace(tmp, self.link)
        self.opens += 1
        return self.slave_name

    def close(self) -> None:
        """Hang the link up: remove the symlink and close both descriptors."""
        if self.link is not None and self.link.is_symlink() \
                and os.readlink(self.link) == self.slave_name:
            self.link.unlink()
        for fd in (self.master, self._slave):
            if fd is not None:
                os.close(fd)
        self.master = self._slave = None
        self.bytes_dropped += len(self._backlog)
        self._backlog.clear()

    def write(self, data: bytes) -> int:
        """Write what the pty takes without blocking, keep up to the backlog, drop the rest.

        Returns
        -------
        int
            Bytes of ``data`` kept (written or held in the backlog; the others are lost, like
            bytes into a full UART).
        """
        if self.master is None:
            self.bytes_dropped += len(data)
            return 0
        if self._backlog:
            self._backlog = self._backlog[self._write_now(self._backlog):]
        rest = memoryview(data)
        if not self._backlog:
            rest = rest[self._write_now(rest):]
        keep = min(len(rest), self.backlog_bytes - len(self._backlog))
        self._backlog += rest[:keep]
        self.bytes_dropped += len(rest) - keep
        return len(data) - (len(rest) - keep)

    def _write_now(self, data: bytes | bytearray | memoryview) -> int:
        """Write to the pty until it is full; return the bytes written."""
        master = self.fileno()
        done = 0
        view = memoryview(data)
        while done < len(view):
            try:
                n = os.write(master, view[done:])
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EAGAIN):
                    break
                raise
            if n <= 0:
                break
            done += n
        self.bytes_written += done
        return done

    def read(self, size: int = 65536) -> bytes:
        """Return the bytes the driver sent that are waiting (b'' when none)."""
        if self.master is None:
            return b''
        try:
            data = os.read(self.master, size)
        except BlockingIOError:
            return b''
        except OSError as exc:
            if exc.errno == errno.EIO:
                return b''
            raise
        self.bytes_read += len(data)
        return data
