"""The default accelerometer-block dialect ``bacal-frame/1``: codec and streaming decoder.

The block electronics send fixed-size binary frames at a fixed rate. All fields are
little-endian; a frame is 25 bytes (docs/DESIGN.md §4.2):

======  ==========  ==========================================================================
offset  type        field
======  ==========  ==========================================================================
0       2 bytes     sync word ``0xA5 0x5A``
2       uint16      sequence counter, +1 per frame, wraps 65535 -> 0
4       uint32      device tick, microseconds of device time, wraps
8       3 x int32   channel outputs x, y, z in device LSB (nominal scale from configuration)
20      uint8       status bits (:class:`~bacal_accel.codec.Status`); bits 4-6 are reserved, 0
21      int16       block temperature in units of 0.01 degC
23      uint16      CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over bytes 2..22
======  ==========  ==========================================================================

:func:`encode_frame` and :func:`decode_frame` convert one
:class:`~bacal_accel.codec.Frame`; :class:`FrameDecoder` cuts a byte stream that may hold
garbage, cut frames and lost frames into frames and counts what it rejects. :class:`Frame1Codec`
is the :class:`~bacal_accel.codec.AccelCodec` of this dialect. The module works on bytes only:
the transport (pyserial, a pty, a file) is the caller's.
"""

import binascii
import struct
from typing import BinaryIO, Iterator

from bacal_accel.codec import (AccelCodec, check_int, check_scale, ChecksumError, DecoderStats,
                               FieldError, Frame, LengthError, MalformedError, Received,
                               STATUS_DEFINED, StreamDecoder, SyncError)

NAME = 'bacal-frame/1'

SYNC = b'\xa5\x5a'
FRAME_SIZE = 25
CRC_INIT = 0xFFFF
SEQ_MODULO = 1 << 16
TICK_MODULO = 1 << 32
INT32_MIN = -(1 << 31)
INT32_MAX = (1 << 31) - 1
INT16_MIN = -(1 << 15)
INT16_MAX = (1 << 15) - 1
TEMPERATURE_LSB_C = 0.01
STATUS_RESERVED = 0xFF & ~STATUS_DEFINED

_BODY = struct.Struct('<HI3iBh')
_CRC = struct.Struct('<H')
_CRC_OFFSET = FRAME_SIZE - _CRC.size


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


def temperature_raw(temperature_c: float) -> int:
    """Return the wire value of a temperature, in 0.01 degC (int16); `FieldError` beyond it."""
    raw = round(temperature_c / TEMPERATURE_LSB_C)
    if not INT16_MIN <= raw <= INT16_MAX:
        raise FieldError(f'temperature_c={temperature_c!r} is outside '
                         f'{INT16_MIN * TEMPERATURE_LSB_C:g}..{INT16_MAX * TEMPERATURE_LSB_C:g} '
                         f'degC')
    return raw


def encode_frame(frame: Frame) -> bytes:
    """Return the 25 wire bytes of ``frame``, CRC included.

    Parameters
    ----------
    frame : Frame
        The frame; its values must fit the wire fields.

    Returns
    -------
    bytes
        ``FRAME_SIZE`` bytes.

    Raises
    ------
    FieldError
        A value does not fit its wire field (the message names the field and the value).
    """
    check_int('seq', frame.seq, 0, SEQ_MODULO - 1)
    check_int('tick_us', frame.tick_us, 0, TICK_MODULO - 1)
    for axis, value in zip('xyz', frame.counts):
        check_int(f'counts[{axis}]', value, INT32_MIN, INT32_MAX)
    body = _BODY.pack(frame.seq, frame.tick_us, *frame.counts, frame.status,
                      temperature_raw(frame.temperature_c))
    return SYNC + body + _CRC.pack(crc16_ccitt_false(body))


def _unpack(buf: bytes | bytearray | memoryview, offset: int) -> Frame:
    seq, tick, x, y, z, status, temperature = _BODY.unpack_from(buf, offset + len(SYNC))
    return Frame(seq, tick, (x, y, z), status, temperature * TEMPERATURE_LSB_C)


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
    LengthError
        ``data`` is not ``FRAME_SIZE`` bytes long.
    SyncError
        ``data`` does not start with :data:`SYNC`.
    ChecksumError
        The CRC does not match (the message gives the sent and the computed CRC).
    MalformedError
        Reserved status bits are set.
    """
    if len(data) != FRAME_SIZE:
        raise LengthError(f'a frame is {FRAME_SIZE} bytes, got {len(data)}')
    if data[:len(SYNC)] != SYNC:
        raise SyncError(f'frame starts with {bytes(data[:2]).hex()}, expected {SYNC.hex()}')
    ok, computed, sent = _crc_ok(data, 0)
    if not ok:
        raise ChecksumError(
            f'CRC mismatch: frame says 0x{sent:04x}, contents give 0x{computed:04x}')
    frame = _unpack(data, 0)
    if frame.status & STATUS_RESERVED:
        reserved = frame.status & STATUS_RESERVED
        raise MalformedError(f'status=0x{frame.status:02x} sets reserved bits 0x{reserved:02x}')
    return frame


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
    FieldError
        The value does not fit an int32 at this scale (over-range: the caller decides how the
        device saturates and flags it).
    """
    counts = value_mps2 / check_scale(scale_mps2_per_lsb)
    if not INT32_MIN <= counts <= INT32_MAX:
        raise FieldError(
            f'value_mps2={value_mps2!r} is {counts:.6g} LSB at scale {scale_mps2_per_lsb!r}, '
            f'outside the int32 range')
    return int(round(counts))


class FrameDecoder(StreamDecoder):
    """Cut a ``bacal-frame/1`` stream into frames; resynchronise and count every rejection.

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


class Frame1Codec(AccelCodec):
    """The :class:`~bacal_accel.codec.AccelCodec` of ``bacal-frame/1``."""

    name = NAME
    frame_size = FRAME_SIZE
    tick_modulo_us = TICK_MODULO

    def encode(self, frame: Frame) -> bytes:
        """Return the wire bytes of ``frame`` (:func:`encode_frame`)."""
        return encode_frame(frame)

    def decode(self, data: bytes) -> Frame:
        """Decode exactly one frame (:func:`decode_frame`)."""
        return decode_frame(data)

    def decoder(self) -> FrameDecoder:
        """Return a new :class:`FrameDecoder`."""
        return FrameDecoder()
