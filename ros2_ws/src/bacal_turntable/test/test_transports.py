"""TableClient over the pyserial transports the driver opens: ``socket://`` and a pty."""

import os
import select
import socket
import threading
import tty

import pytest
import serial

from bacal_turntable import scpi
from bacal_turntable.codec import get_dialect, ReplyTimeout, Status, TableClient

IDENTITY = scpi.Identity('ACME', 'RT-9', '7', '2.1')


def answer(line: bytes) -> bytes:
    """Reply like a manual table at 30 deg; MOVE is refused as on a manual table."""
    try:
        command = scpi.parse_command(line)
    except scpi.CommandError as exc:
        return scpi.format_error(exc.code, exc.text)
    if command.request is scpi.Request.IDENTIFY:
        return scpi.format_identity(IDENTITY)
    if command.request is scpi.Request.MEASURE:
        return scpi.format_measurement(scpi.Measurement(30.0, 0.0, Status()))
    return scpi.format_error(scpi.SETTINGS_CONFLICT, 'Settings conflict; manual table')


def serve_socket(server: socket.socket, stop: threading.Event) -> None:
    server.settimeout(0.05)
    while not stop.is_set():
        try:
            conn, _ = server.accept()
        except socket.timeout:
            continue
        splitter = scpi.LineSplitter(scpi.MAX_LINE)
        with conn:
            conn.settimeout(0.05)
            while not stop.is_set():
                try:
                    data = conn.recv(4096)
                except socket.timeout:
                    continue
                if not data:
                    break
                splitter.feed(data)
                while (line := splitter.pop()) is not None:
                    conn.sendall(answer(line))


@pytest.fixture
def socket_url():
    server = socket.create_server(('127.0.0.1', 0))
    stop = threading.Event()
    thread = threading.Thread(target=serve_socket, args=(server, stop), daemon=True)
    thread.start()
    yield f'socket://127.0.0.1:{server.getsockname()[1]}'
    stop.set()
    thread.join(5)
    server.close()


def exercise(port: serial.SerialBase) -> None:
    client = TableClient(port, get_dialect('bacal-scpi/1'))
    assert client.identify() == IDENTITY
    assert client.measure().angle_deg == 30.0
    with pytest.raises(scpi.DeviceError, match=r'-221: Settings conflict; manual table'):
        client.move(10.0)
    assert client.measure().angle_deg == 30.0


def test_client_over_socket_url(socket_url):
    port = serial.serial_for_url(socket_url, timeout=1.0)
    try:
        exercise(port)
    finally:
        port.close()


def test_client_over_a_pty():
    master, slave = os.openpty()
    tty.setraw(slave)
    stop = threading.Event()

    def serve() -> None:
        splitter = scpi.LineSplitter(scpi.MAX_LINE)
        while not stop.is_set():
            if select.select([master], [], [], 0.05)[0]:
                splitter.feed(os.read(master, 4096))
                while (line := splitter.pop()) is not None:
                    os.write(master, answer(line))

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    port = serial.serial_for_url(os.ttyname(slave), baudrate=115200, timeout=1.0)
    try:
        exercise(port)
    finally:
        stop.set()
        thread.join(5)
        port.close()
        os.close(master)
        os.close(slave)


def test_a_pty_nobody_answers_times_out_within_the_port_timeout():
    master, slave = os.openpty()
    tty.setraw(slave)
    port = serial.serial_for_url(os.ttyname(slave), timeout=0.05)
    try:
        with pytest.raises(ReplyTimeout, match=r'no reply line before the read timeout'):
            TableClient(port, get_dialect('bacal-scpi/1')).measure()
    finally:
        port.close()
        os.close(master)
        os.close(slave)
