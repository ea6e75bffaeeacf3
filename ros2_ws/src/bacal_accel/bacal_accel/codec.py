"""Dialect-independent part of the accelerometer-block link: values, errors, codec, registry.

A dialect (the default is ``bacal-frame/1`` in :mod:`bacal_accel.frame1`) is a subclass of
:class:`AccelCodec`: it turns one :class:`Frame` into wire bytes and back (emulator side and
tests), and makes the :class:`StreamDecoder` the node feeds with whatever the port delivers. The
decoder cuts the stream into :class:`Received` frames, resynchronises after garbage and counts
every byte and frame it rejects in :class:`DecoderStats`; the window averaging and the node see
only these types. Another dialect is a new module with an :class:`AccelCodec` subclass and one
line in :data:`KNOWN_DIALECTS` (or a call to :func:`register_dialect`); the node picks it with
its ``protocol`` parameter and does not change.

Values here are in device units as the node needs them: channel outputs in LSB of the nominal
scale (the node's ``scale_mps2_per_lsb``), the device tick in microseconds, the temperature in
degC, the status as :class:`Status` bits (a dialect maps its own flags onto them).
"""

from abc import ABC, abstractmethod
from dataclasses import dataclass
import enum
import math
from typing import NamedTuple

from bacal_ros.dialects import DialectRegistry


class ProtocolError(ValueError):
    """Base of every error of the accelerometer link."""


class FieldError(ProtocolError):
    """A value does not fit its field (in :class:`Frame`, or on the wire of a dialect)."""


class LengthError(ProtocolError):
    """A buffer given as one frame does not have the dialect's frame size."""


class SyncError(ProtocolError):
    """A frame does not start with the dialect's sync word."""


class ChecksumError(ProtocolError):
    """The checksum of a frame does not match its contents."""


class MalformedError(ProtocolError):
    """A frame with a valid checksum holds values the dialect does not define."""


class DialectError(ProtocolError):
    """No dialect of that name, or a codec class that cannot be registered."""


class Status(enum.IntFlag):
    """Status bits of a frame (the bits of the node's ``reject_status_mask``)."""

    OVER_RANGE_X = 0x01
    OVER_RANGE_Y = 0x02
    OVER_RANGE_Z = 0x04
    TEMPERATURE_NOT_SETTLED = 0x08
    SELF_TEST_FAULT = 0x80


STATUS_DEFINED = int(Status.OVER_RANGE_X | Status.OVER_RANGE_Y | Status.OVER_RANGE_Z
                     | Status.TEMPERATURE_NOT_SETTLED | Status.SELF_TEST_FAULT)
STATUS_BIT_NAMES: dict[int, str] = {int(s): str(s.name).lower() for s in Status}


def check_int(name: str, value: int, low: int, high: float) -> int:
    """Return ``value`` if it is an int within ``low..high``, else raise `FieldError`."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise FieldError(f'{name} must be an int, got {value!r}')
    if not low <= value <= high:
        raise FieldError(f'{name}={value} is outside {low}..{high}')
    return value


def check_scale(scale_mps2_per_lsb: float) -> float:
    """Return the nominal scale if it is a positive finite number, else raise ``ValueError``."""
    if not (isinstance(scale_mps2_per_lsb, (int, float)) and 0.0 < scale_mps2_per_lsb < math.inf):
        raise ValueError(
            f'scale_mps2_per_lsb must be positive and finite, got {scale_mps2_per_lsb!r}')
    return float(scale_mps2_per_lsb)


@dataclass(frozen=True)
class Frame:
    """One sample of the block electronics, in device units.

    The ranges checked here are the dialect-independent ones; a dialect's ``encode`` checks
    that the values fit its wire fields (counter widths, int32 outputs, temperature LSB).

    Parameters
    ----------
    seq : int
        Sequence counter, >= 0 (it wraps at the dialect's counter width).
    tick_us : int
        Device tick, microseconds of device time, >= 0 (wraps).
    counts : tuple of 3 int
        Channel outputs x, y, z in device LSB.
    status : int
        :class:`Status` bits, 0..255. Bits no status defines may be set here (to emulate a
        faulty device); the dialect's decoder rejects them.
    temperature_c : float
        Block temperature, degC (finite).
    """

    seq: int
    tick_us: int
    counts: tuple[int, int, int]
    status: int = 0
    temperature_c: float = 0.0

    def __post_init__(self) -> None:
        check_int('seq', self.seq, 0, math.inf)
        check_int('tick_us', self.tick_us, 0, math.inf)
        if not isinstance(self.counts, tuple) or len(self.counts) != 3:
            raise FieldError(f'counts must be a tuple of 3 ints, got {self.counts!r}')
        for axis, value in zip('xyz', self.counts):
            if isinstance(value, bool) or not isinstance(value, int):
                raise FieldError(f'counts[{axis}] must be an int, got {value!r}')
        check_int('status', self.status, 0, 0xFF)
        t = self.temperature_c
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
            raise FieldError(f'temperature_c must be a finite number of degC, got {t!r}')


class Received(NamedTuple):
    """A frame delivered by a :class:`StreamDecoder` with what it knows about its place."""

    frame: Frame
    missing_before: int
    """Sequence numbers skipped between the previous delivered frame and this one (0: none)."""
    seq_jump: bool = False
    """The sequence counter went backwards or repeated before this frame."""

    @property
    def continuous(self) -> bool:
        """Whether this frame directly follows the previous delivered one."""
        return self.missing_before == 0 and not self.seq_jump


@dataclass
class DecoderStats:
    """Counters of a :class:`StreamDecoder`; every byte received ends in exactly one of them.

    ``frames_dropped`` counts sequence numbers missing from the delivered stream whatever the
    cause (lost on the link, or arrived corrupt or malformed), ``seq_gaps`` the places where
    such a gap occurred, ``seq_jumps`` the places where the counter went backwards or repeated
    (a device restart or a duplicated frame: no count of lost frames is possible there).
    ``resyncs`` counts the times bytes had to be discarded before a valid frame was found
    (the stream started mid-frame, garbage, a corrupt or a cut frame).
    """

    bytes_received: int = 0
    bytes_discarded: int = 0
    frames_ok: int = 0
    frames_corrupt: int = 0
    frames_malformed: int = 0
    frames_dropped: int = 0
    seq_gaps: int = 0
    seq_jumps: int = 0
    resyncs: int = 0


class StreamDecoder(ABC):
    """Cut a byte stream into frames, resynchronise after garbage, count every rejection."""

    stats: DecoderStats

    @abstractmethod
    def feed(self, data: bytes | bytearray | memoryview) -> list[Received]:
        """Add received bytes (cut anywhere); return the frames they complete, in stream order."""

    @abstractmethod
    def reset_sequence(self) -> None:
        """Forget the last sequence number and the buffered bytes (a new link: a reconnect)."""

    @property
    @abstractmethod
    def buffered(self) -> int:
        """Bytes held back because they may still become a frame."""


class AccelCodec(ABC):
    """An accelerometer-block dialect: frames to bytes and back, and its stream decoder."""

    #: Name of the dialect, the value of the node's ``protocol`` parameter.
    name: str = ''
    #: Bytes of one frame on the wire.
    frame_size: int = 0
    #: The device tick wraps at this many microseconds.
    tick_modulo_us: int = 0

    @abstractmethod
    def encode(self, frame: Frame) -> bytes:
        """Return the wire bytes of ``frame``; `FieldError` if a value does not fit the wire."""

    @abstractmethod
    def decode(self, data: bytes) -> Frame:
        """Decode exactly one frame.

        Raises `LengthError`, `SyncError`, `ChecksumError` or `MalformedError`, naming the
        offending value.
        """

    @abstractmethod
    def decoder(self) -> StreamDecoder:
        """Return a new stream decoder of this dialect."""


#: Dialect name -> ``module:class`` of its codec, imported on first use.
KNOWN_DIALECTS: dict[str, str] = {
    'bacal-frame/1': 'bacal_accel.frame1:Frame1Codec',
}


def _check_frame_size(codec_class: type[AccelCodec]) -> None:
    if codec_class.frame_size < 1:
        raise DialectError(f'codec_class {codec_class.__name__} has frame_size='
                           f'{codec_class.frame_size!r}, expected at least 1 byte')


DIALECTS = DialectRegistry[AccelCodec]('accelerometer', KNOWN_DIALECTS, DialectError,
                                       _check_frame_size)
register_dialect = DIALECTS.register
dialect_names = DIALECTS.names
get_dialect = DIALECTS.get
