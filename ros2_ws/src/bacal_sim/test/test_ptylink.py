"""Pty ports of the virtual devices: the tty buffer, the backlog in front of it, hang-ups."""

import os
import time

import pytest

from bacal_sim.ptylink import PtyPort
from bacal_sim.stand import TTY_BUFFER_BYTES


def drain(fd: int) -> bytes:
    out = bytearray()
    os.set_blocking(fd, False)
    while True:
        try:
            chunk = os.read(fd, 65536)
        except BlockingIOError:
            return bytes(out)
        if not chunk:
            return bytes(out)
        out += chunk


def pattern(n: int) -> bytes:
    return bytes(i % 251 for i in range(n))


def open_reader(port: PtyPort) -> int:
    return os.open(port.slave_name, os.O_RDONLY | os.O_NOCTTY)


def test_without_a_backlog_what_the_tty_cannot_take_is_dropped_and_counted(tmp_path):
    port = PtyPort(tmp_path / 'dev')
    port.create()
    data = pattern(4 * TTY_BUFFER_BYTES)
    kept = port.write(data)
    assert 0 < kept < len(data)
    assert port.bytes_dropped == len(data) - kept == len(data) - port.bytes_written
    port.close()


def test_the_backlog_keeps_bytes_in_order_until_the_reader_catches_up(tmp_path):
    port = PtyPort(tmp_path / 'dev', backlog_bytes=3 * TTY_BUFFER_BYTES)
    port.create()
    reader = open_reader(port)
    data = pattern(3 * TTY_BUFFER_BYTES)
    assert port.write(data) == len(data)
    assert port.bytes_dropped == 0
    got = bytearray()
    deadline = time.monotonic() + 10.0  # the pty passes bytes on asynchronously
    while len(got) < len(data) and time.monotonic() < deadline:
        got += drain(reader)
        port.write(b'')
        time.sleep(0.005)
    assert bytes(got) == data
    os.close(reader)
    port.close()


def test_beyond_the_backlog_bytes_are_dropped_and_a_hang_up_loses_the_backlog(tmp_path):
    port = PtyPort(tmp_path / 'dev', backlog_bytes=1000)
    port.create()
    data = pattern(4 * TTY_BUFFER_BYTES)
    kept = port.write(data)
    assert kept == port.bytes_written + 1000
    assert port.bytes_dropped == len(data) - kept
    port.close()
    assert port.bytes_dropped == len(data) - port.bytes_written
    assert port.write(b'x') == 0


def test_a_negative_backlog_is_refused():
    with pytest.raises(ValueError, match='backlog_bytes must be >= 0, got -1'):
        PtyPort(None, backlog_bytes=-1)
