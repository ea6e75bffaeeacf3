"""Operator-read dialect ``bacal-display/1``: reading lines, the stream, the driver on a pty."""

import io
import os
import time
import tty

import pytest
import serial

from bacal_turntable.codec import FramingError, get_dialect, ReadingStream, ReplyError
from bacal_turntable.display import DisplayCodec, format_reading, parse_reading

ARCSEC = 1.0 / 3600.0


class Waiting(io.BytesIO):
    """A port whose bytes are all waiting (``in_waiting``), as pyserial reports them."""

    @property
    def in_waiting(self) -> int:
        return len(self.getbuffer()) - self.tell()


@pytest.mark.parametrize('text, degrees', [
    ('45.0034', 45.0034), (' -44,99889 ', -44.99889), ('45 00 12.4', 45 + 12.4 * ARCSEC),
    ('-44°59\'47.6"', -(44 + 59 / 60 + 47.6 * ARCSEC)), ('-0 15 00', -0.25),
    ('359:59:59.6', 360 - 0.4 * ARCSEC), ('+0 00 00.4', 0.4 * ARCSEC)])
def test_readings_in_decimal_degrees_and_in_degrees_minutes_seconds(text, degrees):
    assert parse_reading(text) == pytest.approx(degrees, abs=1e-12)


@pytest.mark.parametrize('text, why', [
    ('', 'decimal degrees or degrees minutes seconds expected'), ('45 12', 'expected'),
    ('abc', 'not a number'), ('nan', 'not finite'), ('45 60 00', 'minutes below 60'),
    ('45 00 60', 'seconds below 60'), ('45.5 00 00', 'whole degrees'),
    ('361', 'beyond ±360°')])
def test_what_is_not_a_reading_is_refused_with_the_reason(text, why):
    with pytest.raises(ValueError, match=why):
        parse_reading(text)


@pytest.mark.parametrize('degrees', [0.0, 45 + 12.4 * ARCSEC, -(179 + 59 / 60 + 59.6 * ARCSEC),
                                     -0.4 * ARCSEC, 359.99])
def test_the_display_form_reads_back_to_a_tenth_of_an_arcsecond(degrees):
    line = format_reading(degrees)
    assert line.endswith(b'\n') and line.count(b' ') == 2
    assert parse_reading(line.decode()) == pytest.approx(degrees, abs=0.05 * ARCSEC)


def test_format_reading_is_the_display_digits():
    assert format_reading(-(44 + 59 / 60 + 47.6 * ARCSEC)) == b'-44 59 47.6\n'
    assert format_reading(5.0) == b'+5 00 00.0\n'


def test_the_dialect_is_registered_and_says_what_the_driver_reports():
    codec = get_dialect('bacal-display/1')
    assert isinstance(codec, DisplayCodec)
    assert codec.angle_resolution_deg * 3600 == pytest.approx(0.4)
    assert codec.identity.model == 'display-only goniometer'
    reading = codec.decode_reading(b'12 30 00.0')
    assert (reading.angle_deg, reading.velocity_deg_s) == (12.5, 0.0)
    assert not reading.status.motorised and not reading.status.moving
    with pytest.raises(ReplyError, match="'twelve' is not a reading"):
        codec.decode_reading(b'twelve')
    with pytest.raises(ReplyError, match='not a reading'):
        codec.decode_reading(b'\xff\xfe')


def test_the_stream_returns_each_complete_line_and_goes_on_after_a_bad_one():
    port = Waiting(b'10.5\nnope\n-3 00 00\n20')
    stream = ReadingStream(port, DisplayCodec())
    assert stream.read().angle_deg == 10.5
    with pytest.raises(ReplyError):
        stream.read()
    assert stream.read().angle_deg == -3.0
    assert stream.read() is None  # '20' has no newline yet
    port.write(b'.25\n')
    port.seek(port.tell() - 4)
    assert stream.read().angle_deg == 20.25


def test_an_overlong_line_is_a_framing_error_and_the_stream_resynchronises():
    port = Waiting(b'1' * 100 + b'\n7.0\n')
    stream = ReadingStream(port, DisplayCodec())
    with pytest.raises(FramingError):
        stream.read()
    assert stream.read().angle_deg == 7.0


def test_the_stream_never_blocks_on_a_pty_without_lines():
    master, slave = os.openpty()
    tty.setraw(slave)
    port = serial.serial_for_url(os.ttyname(slave), timeout=5.0)
    try:
        stream = ReadingStream(port, DisplayCodec())
        t0 = time.monotonic()
        assert stream.read() is None
        assert time.monotonic() - t0 < 1.0  # a blocking read would wait the port's 5 s
        os.write(master, b'+45 00 00.4\n')
        # the pty hands the line to the reader asynchronously: poll until it is there
        deadline = time.monotonic() + 5.0
        while (reading := stream.read()) is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert reading is not None and reading.angle_deg == pytest.approx(45 + 0.4 * ARCSEC)
    finally:
        port.close()
        os.close(master)
        os.close(slave)
