r"""The default turntable protocol ``bacal-scpi/1``: a pure codec for both ends of the line.

ASCII lines in the style of SCPI (IEEE 488.2), ``\n``-terminated (a ``\r`` before it is
accepted), at most :data:`MAX_LINE` bytes without the terminator, one reply line per command
line (docs/DESIGN.md §4.1):

================  ==================================  ========================================
command           reply                               meaning
================  ==================================  ========================================
``*IDN?``         ``MAKER,MODEL,SERIAL,FIRMWARE``     identification
``*RST``          ``OK``                              stop, clear errors
``MEAS?``         ``+45.00000000,+0.00000000,2``      angle deg, velocity deg/s, status bits
``MEAS:ANGL?``    ``+45.00000000``                    angle only, deg
``STAT?``         ``2``                               bits: 0 moving, 1 motorised, 2 fault,
                                                      3 remote (accepts MOVE)
``MOVE <deg>``    ``OK``                              motorised tables: go to the angle (±360)
``STOP``          ``OK``                              stop a move
``SYST:ERR?``     ``0,"No error"``                    last error
================  ==================================  ========================================

Headers are case-insensitive; a parameter is separated from its header by white space. Angles
and velocities are written with 8 decimals (1e-8 deg = 3.6e-5 arcsec); any SCPI decimal number
(``45``, ``+45.0``, ``4.5E+1``) is accepted when read. Status integers with bits above 3 set
are rejected. A failed command replies ``ERR CODE,"TEXT"`` with an SCPI error code
(:data:`ERROR_TEXTS`); a ``"`` inside TEXT is doubled. A command line longer than
:data:`MAX_LINE` is answered with ``ERR -350`` (queue overflow).

Driver side: :class:`ScpiCodec` (the :class:`~bacal_turntable.codec.TableCodec` of this dialect)
or the ``format_command``/``parse_*`` functions. Device side (emulators): a
:class:`LineSplitter` of :data:`MAX_LINE`, :func:`parse_command` and the ``format_*`` reply
functions; a :class:`CommandError` carries the code and text to reply with :func:`format_error`.
"""

from dataclasses import dataclass
import enum
import math
import re

from bacal_turntable.codec import (check_move_angle, CommandError, DeviceError, FramingError,
                                   Identity, LineSplitter, Measurement, ProtocolError, ReplyError,
                                   ReplyTimeout, Status, TableCodec, UnexpectedReply)

__all__ = [
    'ANGLE_DECIMALS', 'ANGLE_RESOLUTION_DEG', 'COMMAND_ERROR', 'Command', 'CommandError',
    'DATA_OUT_OF_RANGE', 'DeviceError', 'ERROR_TEXTS', 'FramingError', 'Identity',
    'LineSplitter', 'MAX_LINE', 'MOVE_LIMIT_DEG', 'Measurement', 'NAME', 'NO_ERROR',
    'ProtocolError', 'QUEUE_OVERFLOW', 'ReplyError', 'ReplyTimeout', 'Request', 'STATUS_BITS',
    'ScpiCodec', 'SETTINGS_CONFLICT', 'Status', 'UNDEFINED_HEADER', 'UnexpectedReply',
    'format_ack', 'format_angle', 'format_command', 'format_error', 'format_identity',
    'format_measurement', 'format_status', 'format_system_error', 'parse_ack', 'parse_angle',
    'parse_command', 'parse_error_reply', 'parse_identity', 'parse_measurement', 'parse_status',
    'parse_system_error', 'status_from_bits', 'status_to_bits',
]

NAME = 'bacal-scpi/1'
MAX_LINE = 256
ANGLE_DECIMALS = 8
ANGLE_RESOLUTION_DEG = 10.0 ** -ANGLE_DECIMALS
MOVE_LIMIT_DEG = 360.0

NO_ERROR = 0
COMMAND_ERROR = -100
UNDEFINED_HEADER = -113
SETTINGS_CONFLICT = -221
DATA_OUT_OF_RANGE = -222
QUEUE_OVERFLOW = -350
ERROR_TEXTS = {
    NO_ERROR: 'No error',
    COMMAND_ERROR: 'Command error',
    UNDEFINED_HEADER: 'Undefined header',
    SETTINGS_CONFLICT: 'Settings conflict',
    DATA_OUT_OF_RANGE: 'Data out of range',
    QUEUE_OVERFLOW: 'Queue overflow',
}

#: Status field -> bit value.
STATUS_BITS = {'moving': 1, 'motorised': 2, 'fault': 4, 'remote': 8}
_ALL_BITS = sum(STATUS_BITS.values())

_NUMBER = re.compile(r'[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?')
_INTEGER = re.compile(r'[+-]?\d+')
_SYSTEM_ERROR = re.compile(r'([+-]?\d+),"((?:[^"]|"")*)"')
_TEXT = re.compile(r'[ -~]*')
_ECHO = 40


class Request(enum.Enum):
    """The commands of the dialect; the value is the header as written."""

    IDENTIFY = '*IDN?'
    RESET = '*RST'
    MEASURE = 'MEAS?'
    MEASURE_ANGLE = 'MEAS:ANGL?'
    STATUS = 'STAT?'
    MOVE = 'MOVE'
    STOP = 'STOP'
    ERROR_QUERY = 'SYST:ERR?'


_HEADERS = {request.value: request for request in Request}


@dataclass(frozen=True)
class Command:
    """One command line; ``angle_deg`` (degrees) is set for ``MOVE`` only."""

    request: Request
    angle_deg: float | None = None


def status_to_bits(status: Status) -> int:
    """Return the ``STAT?`` integer of ``status``."""
    return sum(bit for field, bit in STATUS_BITS.items() if getattr(status, field))


def status_from_bits(bits: int) -> Status:
    """Return the :class:`Status` of a ``STAT?`` integer; ValueError for undefined bits."""
    if not 0 <= bits <= _ALL_BITS:
        raise ValueError(f'status bits must be within 0..{_ALL_BITS}, got {bits!r}')
    return Status(**{field: bool(bits & bit) for field, bit in STATUS_BITS.items()})


def _line(text: str) -> bytes:
    data = text.encode('ascii')
    if len(data) > MAX_LINE:
        raise ValueError(f'line of {len(data)} bytes exceeds MAX_LINE={MAX_LINE}: {text[:60]!r}')
    return data + b'\n'


def _number(value: float, name: str) -> str:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'{name} must be finite, got {value!r}')
    return f'{value:+.{ANGLE_DECIMALS}f}'


def _check_text(value: str, name: str, forbidden: str = '') -> str:
    if not isinstance(value, str) or not _TEXT.fullmatch(value):
        raise ValueError(f'{name} must be printable ASCII, got {value!r}')
    bad = [c for c in forbidden if c in value]
    if bad:
        raise ValueError(f'{name} must not contain {bad[0]!r}, got {value!r}')
    return value


# --- driver side: commands ----------------------------------------------------------------


def format_command(command: Command) -> bytes:
    """Return the line of ``command``; ValueError if a MOVE angle is missing or out of range."""
    if command.request is Request.MOVE:
        if command.angle_deg is None:
            raise ValueError('angle_deg is required for MOVE, got None')
        angle = check_move_angle(command.angle_deg, MOVE_LIMIT_DEG)
        return _line(f'MOVE {_number(angle, "angle_deg")}')
    if command.angle_deg is not None:
        raise ValueError(f'angle_deg is only for MOVE, got {command.angle_deg!r} for '
                         f'{command.request.value}')
    return _line(command.request.value)


# --- device side: commands ----------------------------------------------------------------


def _command_error(code: int, detail: str) -> CommandError:
    return CommandError(code, f'{ERROR_TEXTS[code]}; {detail}')


def parse_command(line: bytes) -> Command:
    """Parse one command line (without terminator) on the device side.

    Raises
    ------
    CommandError
        With ``code`` -100 (malformed line or parameter), -113 (unknown header) or -222 (MOVE
        angle out of range) and the text to reply.
    """
    try:
        text = line.decode('ascii')
    except UnicodeDecodeError as exc:
        raise _command_error(COMMAND_ERROR, f'non-ASCII byte 0x{line[exc.start]:02x} at '
                                            f'offset {exc.start}') from None
    if not _TEXT.fullmatch(text.replace('\t', ' ')):
        raise _command_error(COMMAND_ERROR, f'control character in {text[:_ECHO]!r}')
    parts = text.split()
    if not parts:
        raise _command_error(COMMAND_ERROR, 'empty command line')
    header = parts[0].upper()
    request = _HEADERS.get(header)
    if request is None:
        raise _command_error(UNDEFINED_HEADER, parts[0][:_ECHO])
    arguments = parts[1:]
    if request is not Request.MOVE:
        if arguments:
            raise _command_error(COMMAND_ERROR, f'{header} takes no parameter, got '
                                                f'{" ".join(arguments)[:_ECHO]!r}')
        return Command(request)
    if len(arguments) != 1:
        raise _command_error(COMMAND_ERROR, f'MOVE takes one angle in degrees, got '
                                            f'{len(arguments)} parameters')
    if not _NUMBER.fullmatch(arguments[0]):
        raise _command_error(COMMAND_ERROR, f'MOVE angle {arguments[0][:_ECHO]!r} is not a '
                                            f'number')
    angle = float(arguments[0])
    if not abs(angle) <= MOVE_LIMIT_DEG:
        raise _command_error(DATA_OUT_OF_RANGE, f'MOVE angle {arguments[0][:_ECHO]} outside '
                                                f'-{MOVE_LIMIT_DEG:g}..+{MOVE_LIMIT_DEG:g} deg')
    return Command(Request.MOVE, angle)


# --- device side: replies -----------------------------------------------------------------


def format_identity(identity: Identity) -> bytes:
    """Return the ``*IDN?`` reply; ValueError if a field is empty or contains ``,`` or ``"``."""
    for field in ('maker', 'model', 'serial', 'firmware'):
        value = _check_text(getattr(identity, field), field, ',"')
        if not value or value != value.strip():
            raise ValueError(f'{field} must be non-empty without surrounding blanks, '
                             f'got {value!r}')
    return _line(f'{identity.maker},{identity.model},{identity.serial},{identity.firmware}')


def format_ack() -> bytes:
    """Return the ``OK`` reply of ``*RST``, ``MOVE`` and ``STOP``."""
    return b'OK\n'


def format_measurement(measurement: Measurement) -> bytes:
    """Return the ``MEAS?`` reply (angle deg, velocity deg/s, status bits)."""
    return _line(f'{_number(measurement.angle_deg, "angle_deg")},'
                 f'{_number(measurement.velocity_deg_s, "velocity_deg_s")},'
                 f'{status_to_bits(measurement.status)}')


def format_angle(angle_deg: float) -> bytes:
    """Return the ``MEAS:ANGL?`` reply for ``angle_deg`` (degrees)."""
    return _line(_number(angle_deg, 'angle_deg'))


def format_status(status: Status) -> bytes:
    """Return the ``STAT?`` reply."""
    return _line(str(status_to_bits(status)))


def _quoted(code: int, text: str) -> str:
    if not isinstance(code, int) or isinstance(code, bool):
        raise ValueError(f'code must be an int, got {code!r}')
    _check_text(text, 'text')
    return f'{code},"{text.replace(chr(34), chr(34) * 2)}"'


def format_system_error(code: int, text: str) -> bytes:
    """Return the ``SYST:ERR?`` reply ``CODE,"TEXT"`` (``0,"No error"`` when none)."""
    return _line(_quoted(code, text))


def format_error(code: int, text: str) -> bytes:
    """Return the error reply ``ERR CODE,"TEXT"`` of a failed command."""
    if code == NO_ERROR:
        raise ValueError('code must be non-zero in an error reply, got 0')
    return _line(f'ERR {_quoted(code, text)}')


# --- driver side: replies -----------------------------------------------------------------


def _decode(line: bytes) -> str:
    try:
        text = line.decode('ascii')
    except UnicodeDecodeError as exc:
        raise ReplyError(f'non-ASCII byte 0x{line[exc.start]:02x} at offset {exc.start} in '
                         f'reply {line[:60]!r}') from None
    if not text:
        raise ReplyError('empty reply line')
    if not _TEXT.fullmatch(text):
        raise ReplyError(f'control character in reply {text[:60]!r}')
    return text


def parse_error_reply(line: bytes) -> tuple[int, str] | None:
    """Return ``(code, text)`` of an ``ERR`` reply, None for any other line.

    Raises
    ------
    ReplyError
        If the line starts with ``ERR`` but is not ``ERR CODE,"TEXT"``.
    """
    text = _decode(line)
    if not text.startswith('ERR'):
        return None
    match = _SYSTEM_ERROR.fullmatch(text[4:]) if text[3:4] == ' ' else None
    if match is None:
        raise ReplyError(f'malformed error reply {text[:60]!r}, expected ERR CODE,"TEXT"')
    return int(match.group(1)), match.group(2).replace('""', '"')


def _kind(text: str) -> str | None:
    """Guess which request a reply line answers, for the unexpected-reply message."""
    if text == 'OK':
        return 'an acknowledgement (OK)'
    if _SYSTEM_ERROR.fullmatch(text):
        return 'a SYST:ERR? reply'
    fields = text.split(',')
    if len(fields) == 1 and _INTEGER.fullmatch(text):
        return 'a STAT? reply'
    if len(fields) == 1 and _NUMBER.fullmatch(text):
        return 'a MEAS:ANGL? reply'
    if len(fields) == 3 and all(_NUMBER.fullmatch(f) for f in fields):
        return 'a MEAS? reply'
    if len(fields) == 4 and all(f.strip() and '"' not in f for f in fields):
        return 'an *IDN? reply'
    return None


def _reply(line: bytes) -> str:
    error = parse_error_reply(line)
    if error is not None:
        raise DeviceError(*error)
    return _decode(line)


def _unexpected(text: str, label: str, expected: str, own: str) -> ProtocolError:
    kind = _kind(text)
    if kind is not None and kind != own:
        return UnexpectedReply(f'{label} got {kind}: {text[:60]!r}, expected {expected}')
    return ReplyError(f'{label} reply {text[:60]!r} is not {expected}')


def _parse_number(field: str, name: str, request: Request, text: str) -> float:
    if not _NUMBER.fullmatch(field):
        raise ReplyError(f'non-numeric {name} {field[:40]!r} in {request.value} reply '
                         f'{text[:60]!r}')
    value = float(field)
    if not math.isfinite(value):
        raise ReplyError(f'{name} {field[:40]!r} in {request.value} reply overflows a float')
    return value


def _parse_bits(field: str, request: Request, text: str) -> Status:
    if not _INTEGER.fullmatch(field):
        raise ReplyError(f'non-integer status {field[:40]!r} in {request.value} reply '
                         f'{text[:60]!r}')
    try:
        return status_from_bits(int(field))
    except ValueError:
        raise ReplyError(f'status {field} in {request.value} reply has undefined bits '
                         f'(defined: 0..{_ALL_BITS})') from None


def parse_identity(line: bytes) -> Identity:
    """Parse the ``*IDN?`` reply (without terminator)."""
    text = _reply(line)
    kind = _kind(text)
    fields = text.split(',')
    if kind == 'an *IDN? reply':
        return Identity(*(f.strip() for f in fields))
    if kind is None and len(fields) != 4:
        raise ReplyError(f'*IDN? reply {text[:60]!r} has {len(fields)} fields, expected 4 '
                         f'(MAKER,MODEL,SERIAL,FIRMWARE)')
    raise _unexpected(text, Request.IDENTIFY.value, 'MAKER,MODEL,SERIAL,FIRMWARE',
                      'an *IDN? reply')


def parse_measurement(line: bytes) -> Measurement:
    """Parse the ``MEAS?`` reply (without terminator): angle deg, velocity deg/s, status."""
    text = _reply(line)
    fields = text.split(',')
    if len(fields) == 3:
        angle = _parse_number(fields[0], 'angle', Request.MEASURE, text)
        velocity = _parse_number(fields[1], 'velocity', Request.MEASURE, text)
        return Measurement(angle, velocity, _parse_bits(fields[2], Request.MEASURE, text))
    if _kind(text) is None:
        raise ReplyError(f'MEAS? reply {text[:60]!r} has {len(fields)} fields, expected 3 '
                         f'(ANGLE,VELOCITY,STATUS)')
    raise _unexpected(text, Request.MEASURE.value, 'ANGLE,VELOCITY,STATUS', 'a MEAS? reply')


def parse_angle(line: bytes) -> float:
    """Parse the ``MEAS:ANGL?`` reply (without terminator); return degrees."""
    text = _reply(line)
    if ',' not in text and text != 'OK':
        return _parse_number(text, 'angle', Request.MEASURE_ANGLE, text)
    raise _unexpected(text, Request.MEASURE_ANGLE.value, 'an angle', 'a MEAS:ANGL? reply')


def parse_status(line: bytes) -> Status:
    """Parse the ``STAT?`` reply (without terminator)."""
    text = _reply(line)
    if ',' not in text and _INTEGER.fullmatch(text):
        return _parse_bits(text, Request.STATUS, text)
    raise _unexpected(text, Request.STATUS.value, 'an integer of status bits', 'a STAT? reply')


def parse_ack(line: bytes, request: Request | None = None) -> None:
    """Parse the ``OK`` reply of ``request`` (``*RST``, ``MOVE`` or ``STOP``; None: any)."""
    text = _reply(line)
    if text != 'OK':
        label = request.value if request is not None else 'MOVE/STOP/*RST'
        raise _unexpected(text, label, 'OK', 'an acknowledgement (OK)')


def parse_system_error(line: bytes) -> tuple[int, str]:
    """Parse the ``SYST:ERR?`` reply (without terminator); return ``(code, text)``."""
    text = _reply(line)
    match = _SYSTEM_ERROR.fullmatch(text)
    if match is None:
        raise _unexpected(text, Request.ERROR_QUERY.value, 'CODE,"TEXT"', 'a SYST:ERR? reply')
    return int(match.group(1)), match.group(2).replace('""', '"')


class ScpiCodec(TableCodec):
    """The ``bacal-scpi/1`` dialect for :class:`~bacal_turntable.codec.TableClient`."""

    name = NAME
    max_line = MAX_LINE
    angle_resolution_deg = ANGLE_RESOLUTION_DEG

    def encode_identify(self) -> bytes:
        return format_command(Command(Request.IDENTIFY))

    def decode_identify(self, line: bytes) -> Identity:
        return parse_identity(line)

    def encode_measure(self) -> bytes:
        return format_command(Command(Request.MEASURE))

    def decode_measure(self, line: bytes) -> Measurement:
        return parse_measurement(line)

    def encode_status(self) -> bytes:
        return format_command(Command(Request.STATUS))

    def decode_status(self, line: bytes) -> Status:
        return parse_status(line)

    def encode_move(self, angle_deg: float) -> bytes:
        return format_command(Command(Request.MOVE, angle_deg))

    def encode_stop(self) -> bytes:
        return format_command(Command(Request.STOP))

    def encode_reset(self) -> bytes:
        return format_command(Command(Request.RESET))

    def decode_ack(self, line: bytes) -> None:
        parse_ack(line)
