"""Codec tests of ``bacal-scpi/1``: round trips, properties, and one test per failure mode."""

from hypothesis import given, settings, strategies as st
import pytest

from bacal_turntable import scpi
from bacal_turntable.codec import (CommandError, DeviceError, FramingError, get_dialect, Identity,
                                   LineSplitter, Measurement, register_dialect, ReplyError,
                                   ReplyTimeout, Status, TableClient, UnexpectedReply)

angles = st.floats(min_value=-720.0, max_value=720.0, allow_nan=False)
velocities = st.floats(min_value=-100.0, max_value=100.0, allow_nan=False)
statuses = st.builds(Status, st.booleans(), st.booleans(), st.booleans(), st.booleans())
field_text = st.text(alphabet=st.characters(min_codepoint=0x20, max_codepoint=0x7e,
                                            blacklist_characters=',"'),
                     min_size=1, max_size=30).filter(lambda s: s == s.strip())
# Fixed examples per test (derived from its name), no example database: runs are reproducible.
SEEDED = settings(derandomize=True, database=None, max_examples=100)
messages = st.text(alphabet=st.characters(min_codepoint=0x20, max_codepoint=0x7e), max_size=80)


class FakeTransport:
    """A port that replies with scripted bytes and records what was written."""

    def __init__(self, *replies: bytes) -> None:
        self.replies = list(replies)
        self.written: list[bytes] = []
        self.resets = 0

    @property
    def in_waiting(self) -> int:
        return len(self.replies[0]) if self.replies else 0

    def write(self, data: bytes) -> int:
        self.written.append(data)
        return len(data)

    def read(self, size: int = 1) -> bytes:
        if not self.replies:
            return b''
        head = self.replies[0]
        self.replies[0] = head[size:]
        if not self.replies[0]:
            self.replies.pop(0)
        return head[:size]

    def reset_input_buffer(self) -> None:
        self.resets += 1


# --- round trips and properties -----------------------------------------------------------


@SEEDED
@given(angle=angles, velocity=velocities, status=statuses)
def test_measurement_round_trip_within_resolution(angle, velocity, status):
    line = scpi.format_measurement(Measurement(angle, velocity, status))
    assert line.endswith(b'\n') and b'\n' not in line[:-1]
    parsed = scpi.parse_measurement(line[:-1])
    assert abs(parsed.angle_deg - angle) <= scpi.ANGLE_RESOLUTION_DEG / 2 * (1 + 1e-6)
    assert abs(parsed.velocity_deg_s - velocity) <= scpi.ANGLE_RESOLUTION_DEG / 2 * 1.001
    assert parsed.status == status


def test_angle_resolution_is_better_than_a_hundredth_of_an_arcsecond():
    arcsec = 1.0 / 3600.0
    assert scpi.ANGLE_RESOLUTION_DEG <= 0.01 * arcsec
    step = 0.01 * arcsec
    first = scpi.parse_angle(scpi.format_angle(45.0)[:-1])
    second = scpi.parse_angle(scpi.format_angle(45.0 + step)[:-1])
    assert second - first == pytest.approx(step, abs=scpi.ANGLE_RESOLUTION_DEG)


@SEEDED
@given(angle=angles)
def test_angle_query_round_trip(angle):
    parsed = scpi.parse_angle(scpi.format_angle(angle).rstrip(b'\n'))
    assert abs(parsed - angle) <= scpi.ANGLE_RESOLUTION_DEG / 2 * 1.001


@SEEDED
@given(status=statuses)
def test_status_round_trip_and_bits(status):
    line = scpi.format_status(status)
    assert scpi.parse_status(line[:-1]) == status
    assert int(line) == scpi.status_to_bits(status)


def test_status_bits_are_those_of_the_design():
    assert scpi.status_from_bits(2) == Status(motorised=True)
    assert scpi.status_from_bits(1 | 8) == Status(moving=True, remote=True)
    assert scpi.status_to_bits(Status(fault=True)) == 4


@SEEDED
@given(maker=field_text, model=field_text, serial=field_text, firmware=field_text)
def test_identity_round_trip(maker, model, serial, firmware):
    identity = Identity(maker, model, serial, firmware)
    assert scpi.parse_identity(scpi.format_identity(identity)[:-1]) == identity


@SEEDED
@given(code=st.integers(min_value=-999, max_value=-1), text=messages)
def test_error_reply_round_trip_maps_to_device_error(code, text):
    line = scpi.format_error(code, text)[:-1]
    assert scpi.parse_error_reply(line) == (code, text)
    with pytest.raises(DeviceError) as info:
        scpi.parse_measurement(line)
    assert (info.value.code, info.value.text) == (code, text)


@SEEDED
@given(code=st.integers(min_value=-999, max_value=999), text=messages)
def test_system_error_round_trip(code, text):
    assert scpi.parse_system_error(scpi.format_system_error(code, text)[:-1]) == (
        code, text)


@SEEDED
@given(angle=st.floats(min_value=-360.0, max_value=360.0, allow_nan=False))
def test_move_command_round_trip(angle):
    line = scpi.format_command(scpi.Command(scpi.Request.MOVE, angle))
    command = scpi.parse_command(line[:-1])
    assert command.request is scpi.Request.MOVE
    assert abs(command.angle_deg - angle) <= scpi.ANGLE_RESOLUTION_DEG / 2 * 1.001


PLAIN_REQUESTS = [r for r in scpi.Request if r is not scpi.Request.MOVE]


@pytest.mark.parametrize('request_', PLAIN_REQUESTS)
def test_every_plain_command_round_trips(request_):
    line = scpi.format_command(scpi.Command(request_))
    assert line == request_.value.encode() + b'\n'
    assert scpi.parse_command(line[:-1]) == scpi.Command(request_)


def test_headers_are_case_insensitive_and_crlf_is_accepted():
    splitter = LineSplitter(scpi.MAX_LINE)
    splitter.feed(b'meas:angl?\r\n  move\t-12.5 \n')
    assert scpi.parse_command(splitter.pop()) == scpi.Command(
        scpi.Request.MEASURE_ANGLE)
    assert scpi.parse_command(splitter.pop()) == scpi.Command(scpi.Request.MOVE, -12.5)


def test_scpi_number_forms_are_read():
    assert scpi.parse_angle(b'45') == 45.0
    assert scpi.parse_angle(b'4.5E+1') == 45.0
    assert scpi.parse_angle(b'-.5') == -0.5


@SEEDED
@given(lines=st.lists(st.binary(max_size=20).map(lambda b: b.replace(b'\n', b'')),
                      max_size=10),
       cuts=st.lists(st.integers(min_value=0, max_value=300), max_size=10))
def test_splitter_is_independent_of_chunking(lines, cuts):
    stream = b''.join(line + b'\n' for line in lines)
    splitter = LineSplitter(64)
    edges = sorted({0, len(stream), *(c for c in cuts if c <= len(stream))})
    for start, end in zip(edges, edges[1:]):
        splitter.feed(stream[start:end])
    out = []
    while (line := splitter.pop()) is not None:
        out.append(line)
    assert out == [line[:-1] if line.endswith(b'\r') else line for line in lines]


def test_registry_returns_the_default_dialect_and_accepts_new_ones():
    codec = get_dialect('bacal-scpi/1')
    assert isinstance(codec, scpi.ScpiCodec)

    @register_dialect
    class Other(scpi.ScpiCodec):
        name = 'test-other/1'

    assert isinstance(get_dialect('test-other/1'), Other)


def test_client_transactions_write_commands_and_parse_replies():
    port = FakeTransport(b'ACME,RT-1,0042,1.2\n', b'+10.00000000,-0.50000000,3\n', b'OK\n')
    client = TableClient(port, get_dialect('bacal-scpi/1'))
    assert client.identify() == Identity('ACME', 'RT-1', '0042', '1.2')
    assert client.measure() == Measurement(10.0, -0.5, Status(moving=True, motorised=True))
    client.move(20.0)
    assert port.written == [b'*IDN?\n', b'MEAS?\n', b'MOVE +20.00000000\n']


def test_client_drops_and_counts_stale_lines():
    port = FakeTransport(b'+1.00000000,+0.00000000,0\n+2.00000000,+0.00000000,0\n')
    client = TableClient(port, get_dialect('bacal-scpi/1'))
    assert client.measure().angle_deg == 1.0
    port.replies.append(b'+3.00000000,+0.00000000,0\n')
    assert client.measure().angle_deg == 3.0
    assert client.stale_lines == 1
    client.resync()
    assert port.resets == 1


# --- one test per failure mode ------------------------------------------------------------


def test_garbled_reply_is_a_reply_error():
    with pytest.raises(ReplyError, match=r"MEAS\? reply '#\?!' has 1 fields, expected 3"):
        scpi.parse_measurement(b'#?!')


def test_wrong_field_count_is_a_reply_error():
    with pytest.raises(ReplyError, match=r'has 2 fields, expected 3 \(ANGLE,VELOCITY,STATUS\)'):
        scpi.parse_measurement(b'+1.0,+2.0')


def test_non_numeric_angle_names_the_field_and_value():
    with pytest.raises(ReplyError, match=r"non-numeric angle '12\.3\.4' in MEAS\? reply"):
        scpi.parse_measurement(b'12.3.4,+0.0,0')


def test_non_numeric_velocity_names_the_field_and_value():
    with pytest.raises(ReplyError, match=r"non-numeric velocity 'fast' in MEAS\? reply"):
        scpi.parse_measurement(b'+1.0,fast,0')


def test_overflowing_angle_is_rejected():
    with pytest.raises(ReplyError, match=r"angle '1e999' in MEAS:ANGL\? reply overflows"):
        scpi.parse_angle(b'1e999')


def test_undefined_status_bits_are_rejected():
    with pytest.raises(ReplyError, match=r'status 17 in STAT\? reply has undefined bits'):
        scpi.parse_status(b'17')


def test_non_integer_status_in_measurement_is_rejected():
    with pytest.raises(ReplyError, match=r"non-integer status '2\.0' in MEAS\? reply"):
        scpi.parse_measurement(b'+1.0,+0.0,2.0')


def test_err_reply_maps_to_device_error_with_code_and_text():
    with pytest.raises(DeviceError, match=r'device error -221: Settings conflict; manual') as e:
        scpi.parse_ack(b'ERR -221,"Settings conflict; manual"', scpi.Request.MOVE)
    assert e.value.code == -221
    assert e.value.text == 'Settings conflict; manual'


def test_malformed_err_reply_is_a_reply_error():
    with pytest.raises(ReplyError, match=r"malformed error reply 'ERR oops'"):
        scpi.parse_status(b'ERR oops')


def test_unexpected_reply_to_idn_names_what_it_looks_like():
    with pytest.raises(UnexpectedReply, match=r"\*IDN\? got a MEAS\? reply: '\+1\.0,\+0\.0,2'"):
        scpi.parse_identity(b'+1.0,+0.0,2')


def test_idn_with_wrong_field_count_is_a_reply_error():
    with pytest.raises(ReplyError, match=r"\*IDN\? reply 'ACME,RT-1' has 2 fields, expected 4"):
        scpi.parse_identity(b'ACME,RT-1')


def test_unexpected_reply_to_move():
    with pytest.raises(UnexpectedReply, match=r"MOVE got a STAT\? reply: '2', expected OK"):
        scpi.parse_ack(b'2', scpi.Request.MOVE)


def test_unexpected_reply_to_meas_is_an_identity():
    with pytest.raises(UnexpectedReply, match=r'MEAS\? got an \*IDN\? reply'):
        scpi.parse_measurement(b'ACME,RT-1,0042,1.2')


def test_non_ascii_reply_is_a_reply_error():
    with pytest.raises(ReplyError, match=r'non-ASCII byte 0xb0 at offset 5'):
        scpi.parse_angle(b'+45.0\xb0')


def test_empty_reply_line_is_a_reply_error():
    with pytest.raises(ReplyError, match=r'empty reply line'):
        scpi.parse_status(b'')


def test_overlong_line_is_a_framing_error_and_the_stream_resynchronises():
    splitter = LineSplitter(scpi.MAX_LINE)
    with pytest.raises(FramingError, match=r'line of 300\+ bytes exceeds the limit of 256'):
        splitter.feed(b'9' * 300)
    splitter.feed(b'999\nOK\n')
    assert splitter.pop() == b'OK'


def test_timeout_on_empty_read_is_a_reply_timeout():
    client = TableClient(FakeTransport(), get_dialect('bacal-scpi/1'))
    with pytest.raises(ReplyTimeout, match=r'no reply line before the read timeout$'):
        client.measure()


def test_timeout_in_the_middle_of_a_line_says_how_much_arrived():
    client = TableClient(FakeTransport(b'+45.0,+0'), get_dialect('bacal-scpi/1'))
    with pytest.raises(ReplyTimeout, match=r'\(8 bytes without a newline\)'):
        client.measure()


def test_unknown_dialect_lists_the_known_ones():
    with pytest.raises(ValueError, match=r"protocol 'nope/9' is not a known .*bacal-scpi/1"):
        get_dialect('nope/9')


def test_move_out_of_range_is_refused_before_sending():
    with pytest.raises(ValueError, match=r'angle_deg must be finite and within ±360 deg, got 361'):
        get_dialect('bacal-scpi/1').encode_move(361.0)


def test_move_nan_is_refused_before_sending():
    with pytest.raises(ValueError, match=r'angle_deg must be finite .* got nan'):
        get_dialect('bacal-scpi/1').encode_move(float('nan'))


def test_identity_field_with_comma_is_refused():
    with pytest.raises(ValueError, match=r"serial must not contain ','"):
        scpi.format_identity(Identity('ACME', 'RT-1', '00,42', '1.2'))


def test_error_reply_with_code_zero_is_refused():
    with pytest.raises(ValueError, match=r'code must be non-zero in an error reply'):
        scpi.format_error(0, 'No error')


# --- device side: one test per command error ----------------------------------------------


@pytest.mark.parametrize('line, code, text', [
    (b'FOO?', -113, r'Undefined header; FOO\?'),
    (b'MOVE', -100, r'Command error; MOVE takes one angle in degrees, got 0 parameters'),
    (b'MOVE 1 2', -100, r'MOVE takes one angle in degrees, got 2 parameters'),
    (b'MOVE ten', -100, r"MOVE angle 'ten' is not a number"),
    (b'MOVE 360.5', -222, r'Data out of range; MOVE angle 360.5 outside -360..\+360 deg'),
    (b'STAT? 1', -100, r"STAT\? takes no parameter, got '1'"),
    (b'   ', -100, r'empty command line'),
    (b'MEAS?\xff', -100, r'non-ASCII byte 0xff at offset 5'),
    (b'MEAS?\x07', -100, r'control character'),
])
def test_device_side_command_errors_carry_the_scpi_code(line, code, text):
    with pytest.raises(CommandError, match=text) as info:
        scpi.parse_command(line)
    assert info.value.code == code
    reply = scpi.format_error(info.value.code, info.value.text)
    assert scpi.parse_error_reply(reply[:-1]) == (code, info.value.text)
