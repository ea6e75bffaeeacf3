"""Accelerometer-block frame protocol ``bacal-frame/1``: codec and streaming decoder.

The block electronics send fixed-size binary frames at a fixed rate. All fields are
little-endian; a frame is 25 bytes (docs/DESIGN.md §4.2):

======  ==========  ==========================================================================
offset  type        field
======  ==========  ==========================================================================
0       2 bytes     sync word ``0xA5 0x5A``
2       uint16      sequence counter, +1 per frame, wraps 65535 -> 0
4       uint32      device tick, microseconds of device time, wraps
8       3 x int32   channel outputs x, y, z in device LSB (nominal scale from configuration)
20      uint8       status bits (:class:`Status`); bits 4-6 are reserved and must be 0
21      int16       block temperature in units of 0.01 degC
23      uint16      CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over bytes 2..22
======  ==========  ==========================================================================

:func:`encode_frame` and :func:`decode_frame` convert one frame; :class:`FrameDecoder` cuts a
byte stream that may hold garbage, cut frames and lost frames into frames and counts what it
rejects. The module works on bytes only: the transport (pyserial, a pty, a file) is the caller's.
"""

import binascii
from dataclasses import dataclass
import enum
import math
import struct
from typing import BinaryIO, Iterator, NamedTuple

SYNC = b'\xa5\x5a'
FRAME_SIZE = 25
CRC_INIT = 0xFFFF
SEQ_MODULO = 1 << 16
TICK_MODULO = 1 << 32
INT32_MIN = -(1 << 31)
INT32_MAX = (1 << 31) - 1
DEFAULT_SCALE_MPS2_PER_LSB = 1e-7
TEMPERATURE_LSB_C = 0.01

_BODY = struct.Struct('<HI3iBh')
_CRC = struct.Struct('<H')
_CRC_OFFSET = FRAME_SIZE - _CRC.size


class Status(enum.IntFlag):
    """Status bits of a frame."""

    OVER_RANGE_X = 0x01
    OVER_RANGE_Y = 0x02
    OVER_RANGE_Z = 0x04
    TEMPERATURE_NOT_SETTLED = 0x08
    SELF_TEST_FAULT = 0x80


STATUS_DEFINED = int(Status.OVER_RANGE_X | Status.OVER_RANGE_Y | Status.OVER_RANGE_Z
                     | Status.TEMPERATURE_NOT_SETTLED | Status.SELF_TEST_FAULT)
STATUS_RESERVED = 0xFF & ~STATUS_DEFINED
STATUS_BIT_NAMES: dict[int, str] = {int(s): str(s.name).lower() for s in Status}


class FrameError(ValueError):
    """Base of every error of the frame protocol."""


class FrameFieldError(FrameError):
    """A field value does not fit its wire type."""


class FrameLengthError(FrameError):
    """A buffer given as one frame does not have the frame size."""


class FrameSyncError(FrameError):
    """A frame does not start with the sync word."""


class FrameCrcError(FrameError):
    """The CRC of a frame does not match its contents."""


class FrameMalformedError(FrameError):
    """A frame with a valid CRC holds values the protocol does not define."""


def crc16_ccitt_false(data: bytes) -> int:
    """Return the CRC-16/CCITT-FALSE of ``data`` (poly 0x1021, init 0xFFFF, no reflection).

    Parameters
    ----------
    data : bytes
        The bytes to check; for a frame, its bytes 2..22.

    Returns
    -------
    int
        The CRC, 0..65535 (check value of ``b'123456789'`` is 0x29B1).
    """
    return binascii.crc_hqx(data, CRC_INIT)


def _check_range(name: str, value: int, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise FrameFieldError(f'{name} must be an int, got {value!r}')
    if not low <= value <= high:
        raise FrameFieldError(f'{name}={value} is outside {low}..{high}')


@dataclass(frozen=True)
class Frame:
    """One frame as sent by the block electronics, in wire units.

    Parameters
    ----------
    seq : int
        Sequence counter, 0..65535.
    tick_us : int
        Device tick, microseconds of device time, 0..2**32-1.
    counts : tuple of 3 int
        Channel outputs x, y, z in device LSB, each int32.
    status : int
        Status bits (:class:`Status`), 0..255. Reserved bits may be set here (to emulate a
        faulty device); :func:`decode_frame` rejects them.
    temperature_raw : int
        Block temperature in 0.01 degC, int16.
    """

    seq: int
    tick_us: int
    counts: tuple[int, int, int]
    status: int = 0
    temperature_raw: int = 0

    def __post_init__(self) -> None:
        _check_range('seq', self.seq, 0, SEQ_MODULO - 1)
        _check_range('tick_us', self.tick_us, 0, TICK_MODULO - 1)
        if not isinstance(self.counts, tuple) or len(self.counts) != 3:
            raise FrameFieldError(f'counts must be a tuple of 3 ints, got {self.counts!r}')
        for axis, value in zip('xyz', self.counts):
            _check_range(f'counts[{axis}]', value, INT32_MIN, INT32_MAX)
        _check_range('status', self.status, 0, 0xFF)
        _check_range('temperature_raw', self.temperature_raw, -(1 << 15), (1 << 15) - 1)

    @property
    def temperature_c(self) -> float:
        """Block temperature in degC."""
        return self.temperature_raw * TEMPERATURE_LSB_C


def encode_frame(frame: Frame) -> bytes:
    """Return the 25 wire bytes of ``frame``, CRC included.

    Parameters
    ----------
    frame : Frame
        The frame; its fields are range-checked when it is made.

    Returns
    -------
    bytes
        ``FRAME_SIZE`` bytes.
    """
    body = _BODY.pack(frame.seq, frame.tick_us, *frame.counts, frame.status,
                      frame.temperature_raw)
    return SYNC + body + _CRC.pack(crc16_ccitt_false(body))


def _unpack(buf: bytes | bytearray | memoryview, offset: int) -> Frame:
    seq, tick, x, y, z, status, temperature = _BODY.unpack_from(buf, offset + len(SYNC))
    return Frame(seq, tick, (x, y, z), status, temperature)


def _crc_ok(buf: bytes | bytearray | memoryview, offset: int) -> tuple[bool, int, int]:
    computed = crc16_ccitt_false(bytes(buf[offset + len(SYNC):offset + _CRC_OFFSET]))
    (sent,) = _CRC.unpack_from(buf, offset + _CRC_OFFSET)
    return computed == sent, computed, sent


def decode_frame(data: bytes) -> Frame:
    """Decode exactly one frame.

    Parameters
    ----------
    data : bytes
        ``FRAME_SIZE`` bytes.

    Returns
    -------
    Frame
        The decoded frame.

    Raises
    ------
    FrameLengthError
        ``data`` is not ``FRAME_SIZE`` bytes long.
    FrameSyncError
        ``data`` does not start with :data:`SYNC`.
    FrameCrcError
        The CRC does not match (the message gives the sent and the computed CRC).
    FrameMalformedError
        Reserved status bits are set.
    """
    if len(data) != FRAME_SIZE:
        raise FrameLengthError(f'a frame is {FRAME_SIZE} bytes, got {len(data)}')
    if data[:len(SYNC)] != SYNC:
        raise FrameSyncError(f'frame starts with {bytes(data[:2]).hex()}, expected {SYNC.hex()}')
    ok, computed, sent = _crc_ok(data, 0)
    if not ok:
        raise FrameCrcError(
            f'CRC mismatch: frame says 0x{sent:04x}, contents give 0x{computed:04x}')
    frame = _unpack(data, 0)
    if frame.status & STATUS_RESERVED:
        reserved = frame.status & STATUS_RESERVED
        raise FrameMalformedError(
            f'status=0x{frame.status:02x} sets reserved bits 0x{reserved:02x}')
    return frame


def check_scale(scale_mps2_per_lsb: float) -> float:
    """Return the nominal scale if it is a positive finite number, else raise ``ValueError``."""
    if not (isinstance(scale_mps2_per_lsb, (int, float)) and 0.0 < scale_mps2_per_lsb < math.inf):
        raise ValueError(
            f'scale_mps2_per_lsb must be positive and finite, got {scale_mps2_per_lsb!r}')
    return float(scale_mps2_per_lsb)


def counts_from_mps2(value_mps2: float, scale_mps2_per_lsb: float) -> int:
    """Return the device output in LSB nearest to a specific force (the emulator's side).

    Parameters
    ----------
    value_mps2 : float
        Channel output in m/s² at the nominal scale.
    scale_mps2_per_lsb : float
        Nominal scale, m/s² per LSB (> 0).

    Returns
    -------
    int
        The rounded output in LSB.

    Raises
    ------
    FrameFieldError
        The value does not fit an int32 at this scale (over-range: the caller decides how the
        device saturates and flags it).
    """
    counts = value_mps2 / check_scale(scale_mps2_per_lsb)
    if not INT32_MIN <= counts <= INT32_MAX:
        raise FrameFieldError(
            f'value_mps2={value_mps2!r} is {counts:.6g} LSB at scale {scale_mps2_per_lsb!r}, '
            f'outside the int32 range')
    return int(round(counts))


class Received(NamedTuple):
    """A frame delivered by :class:`FrameDecoder` with what the decoder knows about its place."""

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
    """Counters of a :class:`FrameDecoder`; every byte received ends in exactly one of them.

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


class FrameDecoder:
    """Cut a byte stream into frames; resynchronise after garbage and count every rejection.

    The decoder expects a frame at its current position. If the bytes there start with the
    sync word and carry a valid CRC, the frame is taken (and rejected as malformed if reserved
    status bits are set) and the position moves past it. Otherwise the decoder drops one byte
    and searches for the next sync word; the bytes skipped until the next valid frame count as
    discarded and the valid frame completes one resync. A candidate whose CRC fails counts as
    one corrupt frame. A sync word inside a valid frame's payload is never mistaken for a frame
    start, since frames are taken whole. Bytes that may still become a frame stay buffered
    until :meth:`feed` brings more.

    Sequence numbers are checked across delivered frames: a forward jump of ``n`` > 1 counts
    ``n - 1`` dropped frames and one gap; a backward jump or repeat of up to half the counter
    range counts as a jump.
    """

    def __init__(self) -> None:
        self.stats = DecoderStats()
        self._buf = bytearray()
        self._last_seq: int | None = None
        self._discarding = False

    def reset_sequence(self) -> None:
        """Forget the last sequence number and the buffered bytes (a new link, e.g. reconnect)."""
        self._last_seq = None
        self.stats.bytes_discarded += len(self._buf)
        self._buf.clear()
        self._discarding = False

    @property
    def buffered(self) -> int:
        """Bytes held back because they may still become a frame."""
        return len(self._buf)

    def feed(self, data: bytes | bytearray | memoryview) -> list[Received]:
        """Add received bytes; return the frames completed by them, in stream order.

        Parameters
        ----------
        data : bytes-like
            Bytes as read from the transport, cut anywhere.

        Returns
        -------
        list of Received
            The valid frames, each with the count of sequence numbers missing before it.
        """
        stats = self.stats
        stats.bytes_received += len(data)
        buf = self._buf
        buf += data
        out: list[Received] = []
        pos = 0
        end = len(buf)
        while True:
            start = buf.find(SYNC, pos)
            if start < 0:
                keep = 1 if end > pos and buf[end - 1] == SYNC[0] else 0
                self._skip(end - keep - pos)
                pos = end - keep
                break
            if start > pos:
                self._skip(start - pos)
                pos = start
            if end - pos < FRAME_SIZE:
                break
            ok, _, _ = _crc_ok(buf, pos)
            if not ok:
                stats.frames_corrupt += 1
                self._skip(1)
                pos += 1
                continue
            frame = _unpack(buf, pos)
            pos += FRAME_SIZE
            if self._discarding:
                stats.resyncs += 1
                self._discarding = False
            if frame.status & STATUS_RESERVED:
                stats.frames_malformed += 1
                continue
            out.append(self._sequence(frame))
        del buf[:pos]
        return out

    def _skip(self, n: int) -> None:
        if n > 0:
            self.stats.bytes_discarded += n
            self._discarding = True

    def _sequence(self, frame: Frame) -> Received:
        stats = self.stats
        stats.frames_ok += 1
        last = self._last_seq
        self._last_seq = frame.seq
        if last is None:
            return Received(frame, 0)
        step = (frame.seq - last) % SEQ_MODULO
        if step == 1:
            return Received(frame, 0)
        if 0 < step < SEQ_MODULO // 2:
            stats.frames_dropped += step - 1
            stats.seq_gaps += 1
            return Received(frame, step - 1)
        stats.seq_jumps += 1
        return Received(frame, 0, seq_jump=True)


def iter_frames(stream: BinaryIO, decoder: FrameDecoder | None = None,
                chunk_size: int = 4096) -> Iterator[Received]:
    """Yield the frames of a binary stream (a file, a socket's makefile, a capture) to its end.

    Parameters
    ----------
    stream : binary file-like
        Anything with ``read(n) -> bytes``; ``b''`` ends the iteration.
    decoder : FrameDecoder, optional
        Decoder whose counters should accumulate; a new one if omitted.
    chunk_size : int
        Bytes per read (> 0).

    Yields
    ------
    Received
        Each valid frame with its sequence information.
    """
    if chunk_size <= 0:
        raise ValueError(f'chunk_size must be positive, got {chunk_size}')
    decoder = FrameDecoder() if decoder is None else decoder
    while True:
        data = stream.read(chunk_size)
        if not data:
            return
        yield from decoder.feed(data)
