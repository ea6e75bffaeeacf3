"""Dialect-independent part of the turntable link: values, errors, framing, client, registry.

A dialect (the default is ``bacal-scpi/1`` in :mod:`bacal_turntable.scpi`) is a subclass of
:class:`TableCodec` that turns requests into bytes and reply lines into :class:`Identity`,
:class:`Measurement` and :class:`Status` values. The node talks to the table through a
:class:`TableClient`, which owns the transport (any file-like object with ``read(n)`` and
``write(b)``: a pyserial port, a socket wrapper, ``io.BytesIO``) and the line framing. Another
dialect is a new module with a :class:`TableCodec` subclass and one line in
:data:`KNOWN_DIALECTS` (or a call to :func:`register_dialect`); the node does not change.

A table that is never asked — its readings arrive unasked, one per line, as from an operator who
types what a display shows (``bacal-display/1`` in :mod:`bacal_turntable.display`) — is a
:class:`ReadingCodec` read through a :class:`ReadingStream` instead: there is nothing to encode,
so a request/reply codec is the wrong shape. Both kinds share the registry; the node asks which
one it got.

Angles in this module are degrees and velocities deg/s, as on the wire; the node converts to SI.
"""

from abc import ABC, abstractmethod
from dataclasses import dataclass
import math
from typing import Protocol

from bacal_ros.dialects import DialectRegistry


class ProtocolError(Exception):
    """Base of every error of the turntable link."""


class FramingError(ProtocolError):
    """A line could not be delimited: too long, or not ASCII."""


class ReplyTimeout(ProtocolError):
    """The transport returned no (more) bytes before a reply line was complete."""


class ReplyError(ProtocolError):
    """A reply line does not have the form the request calls for."""


class UnexpectedReply(ReplyError):
    """A well-formed reply that belongs to another request (for example a number to ``*IDN?``)."""


class DeviceError(ProtocolError):
    """The device answered with an error reply; ``code`` and ``text`` are the device's."""

    def __init__(self, code: int, text: str) -> None:
        super().__init__(f'device error {code}: {text}')
        self.code = code
        self.text = text


class CommandError(ProtocolError):
    """A command line (device side) is not acceptable; ``code`` is the error code to reply."""

    def __init__(self, code: int, text: str) -> None:
        super().__init__(f'command error {code}: {text}')
        self.code = code
        self.text = text


@dataclass(frozen=True)
class Identity:
    """Identification of the table controller (``*IDN?``)."""

    maker: str
    model: str
    serial: str
    firmware: str


@dataclass(frozen=True)
class Status:
    """Status of the table controller.

    Attributes
    ----------
    moving : bool
        The table is moving under its own drive.
    motorised : bool
        The table has a drive and can execute moves.
    fault : bool
        The controller reports a fault (encoder, drive, limit).
    remote : bool
        The controller accepts motion commands from the link.
    """

    moving: bool = False
    motorised: bool = False
    fault: bool = False
    remote: bool = False


@dataclass(frozen=True)
class Measurement:
    """One reading of the table.

    Attributes
    ----------
    angle_deg : float
        Table reading φ, degrees.
    velocity_deg_s : float
        Angular velocity of the table, deg/s.
    status : Status
        Status at the time of the reading.
    """

    angle_deg: float
    velocity_deg_s: float
    status: Status


def check_move_angle(angle_deg: float, limit_deg: float = 360.0) -> float:
    """Return ``angle_deg`` as a float if it is a finite angle within ±``limit_deg``.

    Parameters
    ----------
    angle_deg : float
        Target angle, degrees.
    limit_deg : float
        Largest accepted magnitude, degrees.

    Raises
    ------
    ValueError
        If ``angle_deg`` is not finite or out of range; the message names the argument.
    """
    value = float(angle_deg)
    if not math.isfinite(value) or abs(value) > limit_deg:
        raise ValueError(f'angle_deg must be finite and within ±{limit_deg:g} deg, '
                         f'got {angle_deg!r}')
    return value


class LineSplitter:
    r"""Cut a byte stream into lines, incrementally (device and driver side alike).

    Lines end with ``\n``; a ``\r`` right before it is dropped. A line longer than
    ``max_length`` bytes (without terminator) raises :class:`FramingError` once; its remaining
    bytes up to the next ``\n`` are discarded, so the stream resynchronises on the next line.

    Parameters
    ----------
    max_length : int
        Longest accepted line, bytes, without the terminator.
    """

    def __init__(self, max_length: int) -> None:
        if max_length < 1:
            raise ValueError(f'max_length must be at least 1, got {max_length!r}')
        self.max_length = max_length
        self._buffer = bytearray()
        self._discarding = False
        self._lines: list[bytes] = []

    def feed(self, data: bytes) -> None:
        """Add received bytes; raise :class:`FramingError` if a line overran ``max_length``."""
        overrun = 0
        pieces = data.split(b'\n')
        for piece in pieces[:-1]:
            if self._discarding:
                self._discarding = False
                continue
            line = bytes(self._buffer + piece)
            self._buffer.clear()
            if line.endswith(b'\r'):
                line = line[:-1]
            if len(line) > self.max_length:
                overrun = max(overrun, len(line))
            else:
                self._lines.append(line)
        if not self._discarding:
            self._buffer += pieces[-1]
            if len(self._buffer) > self.max_length + 1:
                overrun = max(overrun, len(self._buffer))
                self._buffer.clear()
                self._discarding = True
        if overrun:
            raise FramingError(f'line of {overrun}+ bytes exceeds the limit of '
                               f'{self.max_length} bytes; discarded up to the next newline')

    def pop(self) -> bytes | None:
        """Return the oldest complete line (without terminator), or None if there is none."""
        return self._lines.pop(0) if self._lines else None

    def pending(self) -> int:
        """Return the number of complete lines not yet popped."""
        return len(self._lines)

    def buffered(self) -> int:
        """Return the number of bytes of the incomplete line being collected."""
        return len(self._buffer)

    def clear(self) -> None:
        """Forget buffered bytes and lines (after a timeout, to resynchronise)."""
        self._buffer.clear()
        self._lines.clear()
        self._discarding = False


class Transport(Protocol):
    """What :class:`TableClient` needs of a port: pyserial ``Serial`` satisfies it."""

    def read(self, size: int = 1) -> bytes:
        """Return up to ``size`` bytes; ``b''`` when nothing arrived within the timeout."""
        ...

    def write(self, data: bytes) -> int | None:
        """Send ``data``."""
        ...


class TableCodec(ABC):
    """A turntable dialect: requests to bytes and reply lines to values (driver side).

    Every ``decode_*`` takes one reply line without terminator, raises :class:`DeviceError`
    for the dialect's error reply, :class:`UnexpectedReply` for a reply that answers another
    request, :class:`ReplyError` for any other malformed line.
    """

    #: Name of the dialect, the value of the node's ``protocol`` parameter.
    name: str = ''
    #: Longest reply line, bytes, without terminator.
    max_line: int = 256
    #: Best resolution of angles on the wire, degrees.
    angle_resolution_deg: float = 0.0

    @abstractmethod
    def encode_identify(self) -> bytes:
        """Return the identification request."""

    @abstractmethod
    def decode_identify(self, line: bytes) -> Identity:
        """Parse the identification reply."""

    @abstractmethod
    def encode_measure(self) -> bytes:
        """Return the request for angle, velocity and status."""

    @abstractmethod
    def decode_measure(self, line: bytes) -> Measurement:
        """Parse the reply to :meth:`encode_measure`."""

    @abstractmethod
    def encode_status(self) -> bytes:
        """Return the status request."""

    @abstractmethod
    def decode_status(self, line: bytes) -> Status:
        """Parse the status reply."""

    @abstractmethod
    def encode_move(self, angle_deg: float) -> bytes:
        """Return the request to move to ``angle_deg`` (degrees); ValueError if out of range."""

    @abstractmethod
    def encode_stop(self) -> bytes:
        """Return the request to stop a move."""

    @abstractmethod
    def encode_reset(self) -> bytes:
        """Return the request to stop and clear errors."""

    @abstractmethod
    def decode_ack(self, line: bytes) -> None:
        """Parse the acknowledgement of move, stop and reset."""


class TableClient:
    """Request/reply transactions with a table over a transport, one reply line per request.

    Parameters
    ----------
    transport : Transport
        Open port; its read timeout bounds each wait for bytes.
    codec : TableCodec
        The dialect.
    """

    def __init__(self, transport: Transport, codec: TableCodec) -> None:
        self.transport = transport
        self.codec = codec
        self.splitter = LineSplitter(codec.max_line)
        self.stale_lines = 0

    def read_line(self) -> bytes:
        """Return the next reply line; raise :class:`ReplyTimeout` or :class:`FramingError`."""
        while True:
            line = self.splitter.pop()
            if line is not None:
                return line
            waiting = getattr(self.transport, 'in_waiting', 0)
            data = self.transport.read(max(1, int(waiting or 0)))
            if not data:
                partial = self.splitter.buffered()
                self.splitter.clear()
                raise ReplyTimeout('no reply line before the read timeout'
                                   + (f' ({partial} bytes without a newline)' if partial else ''))
            self.splitter.feed(data)

    def transact(self, request: bytes) -> bytes:
        """Send ``request`` and return its reply line.

        Complete lines already buffered are stale (replies to earlier, timed-out requests);
        they are dropped and counted in :attr:`stale_lines`.
        """
        self.stale_lines += self.splitter.pending()
        self.splitter.clear()
        self.transport.write(request)
        return self.read_line()

    def resync(self) -> None:
        """Drop buffered bytes here and in the transport, after an error, to get back in step."""
        self.splitter.clear()
        reset = getattr(self.transport, 'reset_input_buffer', None)
        if reset is not None:
            reset()

    def identify(self) -> Identity:
        """Ask the identification."""
        return self.codec.decode_identify(self.transact(self.codec.encode_identify()))

    def measure(self) -> Measurement:
        """Read angle, velocity and status."""
        return self.codec.decode_measure(self.transact(self.codec.encode_measure()))

    def status(self) -> Status:
        """Read the status."""
        return self.codec.decode_status(self.transact(self.codec.encode_status()))

    def move(self, angle_deg: float) -> None:
        """Command a move to ``angle_deg`` (degrees)."""
        self.codec.decode_ack(self.transact(self.codec.encode_move(angle_deg)))

    def stop(self) -> None:
        """Stop a move."""
        self.codec.decode_ack(self.transact(self.codec.encode_stop()))

    def reset(self) -> None:
        """Stop and clear the device's errors."""
        self.codec.decode_ack(self.transact(self.codec.encode_reset()))


class ReadingCodec(ABC):
    """A dialect without requests: every line that arrives is one reading (driver side)."""

    #: Name of the dialect, the value of the node's ``protocol`` parameter.
    name: str = ''
    #: Longest reading line, bytes, without terminator.
    max_line: int = 64
    #: Best resolution of angles on the wire, degrees.
    angle_resolution_deg: float = 0.0
    #: What the driver reports as the table's identification (there is nothing to ask).
    identity: Identity = Identity('', '', '', '')

    @abstractmethod
    def decode_reading(self, line: bytes) -> Measurement:
        """Parse one reading line; :class:`ReplyError` if it is not a reading."""


class ReadingStream:
    """Readings sent unasked over a transport, one per line: never blocks, never writes.

    Parameters
    ----------
    transport : Transport
        Open port; only bytes already waiting (``in_waiting``) are read.
    codec : ReadingCodec
        The dialect.
    """

    def __init__(self, transport: Transport, codec: ReadingCodec) -> None:
        self.transport = transport
        self.codec = codec
        self.splitter = LineSplitter(codec.max_line)

    def read(self) -> Measurement | None:
        """Return the oldest complete reading, None when none has arrived.

        Raises :class:`FramingError` for an overlong line, :class:`ReplyError` for a line that
        is not a reading; either line is consumed, so the next call goes on after it.
        """
        if not self.splitter.pending():
            waiting = int(getattr(self.transport, 'in_waiting', 0) or 0)
            if waiting:
                self.splitter.feed(self.transport.read(waiting))
        line = self.splitter.pop()
        return None if line is None else self.codec.decode_reading(line)


#: Dialect name -> ``module:class`` of its codec, imported on first use.
KNOWN_DIALECTS: dict[str, str] = {
    'bacal-scpi/1': 'bacal_turntable.scpi:ScpiCodec',
    'bacal-display/1': 'bacal_turntable.display:DisplayCodec',
}
DIALECTS = DialectRegistry[TableCodec | ReadingCodec]('turntable', KNOWN_DIALECTS, ValueError)
register_dialect = DIALECTS.register
dialect_names = DIALECTS.names
get_dialect = DIALECTS.get
