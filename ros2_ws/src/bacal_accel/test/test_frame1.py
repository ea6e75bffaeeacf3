"""Tests of the ``bacal-frame/1`` codec and its streaming decoder, one per failure mode."""

import io
import struct

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from bacal_accel.codec import (ChecksumError, DecoderStats, FieldError, Frame, get_dialect,
                               LengthError, MalformedError, Status, SyncError)
from bacal_accel.frame1 import (counts_from_mps2, crc16_ccitt_false, decode_frame, encode_frame,
                                Frame1Codec, FRAME_SIZE, FrameDecoder, iter_frames, SYNC,
                                TEMPERATURE_LSB_C)

INT32 = st.integers(-(1 << 31), (1 << 31) - 1)
VALID_STATUS = st.sampled_from([0, 0x01, 0x02, 0x04, 0x08, 0x80, 0x8F])
FRAMES = st.builds(Frame, seq=st.integers(0, 65535), tick_us=st.integers(0, (1 << 32) - 1),
                   counts=st.tuples(INT32, INT32, INT32), status=VALID_STATUS,
                   temperature_c=st.integers(-32768, 32767).map(lambda r: r * TEMPERATURE_LSB_C))
GARBAGE = st.binary(max_size=60).filter(lambda b: SYNC not in b)


def frame(seq: int, status: int = 0) -> Frame:
    return Frame(seq=seq, tick_us=seq * 1000, counts=(seq, -seq, 98066500), status=status,
                 temperature_c=25.12)


def stream(frames: list[Frame]) -> bytes:
    return b''.join(encode_frame(f) for f in frames)


def test_crc_check_value():
    assert crc16_ccitt_false(b'123456789') == 0x29B1


def test_layout_is_little_endian_per_design():
    data = encode_frame(Frame(seq=0x0102, tick_us=0x03040506, counts=(1, -1, 0x7FFFFFFF),
                              status=0x88, temperature_c=-0.02))
    assert len(data) == FRAME_SIZE == 25
    assert data[:2] == b'\xa5\x5a'
    assert data[2:4] == b'\x02\x01'
    assert data[4:8] == b'\x06\x05\x04\x03'
    assert struct.unpack('<3i', data[8:20]) == (1, -1, 0x7FFFFFFF)
    assert data[20] == 0x88
    assert data[21:23] == b'\xfe\xff'
    assert struct.unpack('<H', data[23:25])[0] == crc16_ccitt_false(data[2:23])


@given(FRAMES)
def test_round_trip(f):
    assert decode_frame(encode_frame(f)) == f


def test_temperature_in_celsius():
    assert frame(0).temperature_c == pytest.approx(25.12)


def test_the_registry_gives_this_codec():
    codec = get_dialect('bacal-frame/1')
    assert isinstance(codec, Frame1Codec) and codec.frame_size == FRAME_SIZE
    assert codec.decode(codec.encode(frame(7))) == frame(7)
    assert isinstance(codec.decoder(), FrameDecoder)


@pytest.mark.parametrize('kwargs, match', [
    ({'seq': 65536}, r'seq=65536 is outside 0\.\.65535'),
    ({'tick_us': 1 << 32}, r'tick_us=4294967296 is outside'),
    ({'counts': (0, 1 << 31, 0)}, r'counts\[y\]=2147483648 is outside'),
    ({'temperature_c': 400.0}, r'temperature_c=400\.0 is outside -327\.68\.\.327\.67 degC'),
])
def test_wire_field_ranges(kwargs, match):
    f = Frame(**({'seq': 0, 'tick_us': 0, 'counts': (0, 0, 0)} | kwargs))
    with pytest.raises(FieldError, match=match):
        encode_frame(f)


def test_decode_wrong_length():
    with pytest.raises(LengthError, match='a frame is 25 bytes, got 24'):
        decode_frame(encode_frame(frame(1))[:-1])


def test_decode_bad_sync():
    data = bytearray(encode_frame(frame(1)))
    data[1] = 0x55
    with pytest.raises(SyncError, match='frame starts with a555, expected a55a'):
        decode_frame(bytes(data))


def test_decode_bad_crc():
    data = bytearray(encode_frame(frame(1)))
    data[10] ^= 0x01
    sent = struct.unpack('<H', data[23:])[0]
    with pytest.raises(ChecksumError, match=f'frame says 0x{sent:04x}, contents give 0x'):
        decode_frame(bytes(data))


def test_decode_reserved_status_bits():
    with pytest.raises(MalformedError, match='status=0x90 sets reserved bits 0x10'):
        decode_frame(encode_frame(frame(1, status=0x90)))


def test_counts_from_mps2():
    assert counts_from_mps2(9.80665, 1e-7) == 98066500
    assert counts_from_mps2(-1e-7, 1e-7) == -1
    with pytest.raises(FieldError, match=r'value_mps2=300\.0 is 3e\+09 LSB'):
        counts_from_mps2(300.0, 1e-7)
    with pytest.raises(ValueError, match='scale_mps2_per_lsb must be positive and finite'):
        counts_from_mps2(1.0, 0.0)


def test_status_bits_match_design():
    assert Status.OVER_RANGE_X == 1 and Status.OVER_RANGE_Y == 2 and Status.OVER_RANGE_Z == 4
    assert Status.TEMPERATURE_NOT_SETTLED == 8 and Status.SELF_TEST_FAULT == 128


# --- streaming decoder -------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(GARBAGE, FRAMES), max_size=12), GARBAGE, st.data())
def test_decoder_yields_exactly_the_frames(items, tail, data):
    """Random frames, garbage between them, the stream cut at random byte boundaries."""
    wire = b''.join(g + encode_frame(f) for g, f in items) + tail
    cuts = sorted(data.draw(st.lists(st.integers(0, len(wire)), max_size=10)))
    decoder = FrameDecoder()
    out = []
    for a, b in zip([0] + cuts, cuts + [len(wire)]):
        out += decoder.feed(wire[a:b])
    assert [r.frame for r in out] == [f for _, f in items]
    stats = decoder.stats
    assert stats.frames_ok == len(items)
    assert stats.frames_corrupt == 0 and stats.frames_malformed == 0
    # every byte is accounted for: delivered, discarded or still buffered
    assert (stats.bytes_discarded + FRAME_SIZE * stats.frames_ok + decoder.buffered
            == stats.bytes_received == len(wire))
    assert stats.bytes_discarded + decoder.buffered == sum(len(g) for g, _ in items) + len(tail)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 65535), st.integers(1, 30), st.integers(1, 25))
def test_consecutive_frames_have_no_gap_across_wrap(first, n, chunk):
    frames = [frame((first + i) % 65536) for i in range(n)]
    wire = stream(frames)
    decoder = FrameDecoder()
    out = []
    for i in range(0, len(wire), chunk):
        out += decoder.feed(wire[i:i + chunk])
    assert [r.frame for r in out] == frames
    assert all(r.continuous for r in out)
    assert decoder.stats == DecoderStats(bytes_received=len(wire), frames_ok=n)


def test_sequence_wrap_is_not_a_gap():
    decoder = FrameDecoder()
    out = decoder.feed(stream([frame(65534), frame(65535), frame(0), frame(1)]))
    assert [r.missing_before for r in out] == [0, 0, 0, 0]
    assert decoder.stats.frames_dropped == 0 and decoder.stats.seq_gaps == 0


def test_sequence_gap_counts_dropped_frames():
    decoder = FrameDecoder()
    out = decoder.feed(stream([frame(10), frame(11), frame(15), frame(16), frame(18)]))
    assert [r.missing_before for r in out] == [0, 0, 3, 0, 1]
    assert decoder.stats.frames_dropped == 4
    assert decoder.stats.seq_gaps == 2
    assert decoder.stats.resyncs == 0 and decoder.stats.bytes_discarded == 0


def test_sequence_gap_across_wrap():
    decoder = FrameDecoder()
    out = decoder.feed(stream([frame(65533), frame(2)]))
    assert out[1].missing_before == 4
    assert decoder.stats.frames_dropped == 4


def test_sequence_going_back_is_a_jump_not_a_drop():
    decoder = FrameDecoder()
    out = decoder.feed(stream([frame(100), frame(100), frame(3)]))
    assert [r.seq_jump for r in out] == [False, True, True]
    assert not out[1].continuous
    assert decoder.stats.seq_jumps == 2 and decoder.stats.frames_dropped == 0


def test_garbage_prefix_is_discarded_with_one_resync():
    decoder = FrameDecoder()
    out = decoder.feed(b'\x00\x13\xa5\xffgarbage' + stream([frame(1), frame(2)]))
    assert [r.frame.seq for r in out] == [1, 2]
    assert decoder.stats.bytes_discarded == 11
    assert decoder.stats.resyncs == 1
    assert decoder.stats.frames_corrupt == 0


def test_bad_crc_frame_is_counted_corrupt_and_dropped():
    wire = bytearray(stream([frame(1), frame(2), frame(3)]))
    wire[FRAME_SIZE + 12] ^= 0x40
    decoder = FrameDecoder()
    out = decoder.feed(bytes(wire))
    assert [r.frame.seq for r in out] == [1, 3]
    assert out[1].missing_before == 1
    s = decoder.stats
    assert (s.frames_ok, s.frames_corrupt, s.frames_dropped, s.resyncs) == (2, 1, 1, 1)
    assert s.bytes_discarded == FRAME_SIZE


def test_truncated_frame_is_discarded_and_the_next_frame_kept():
    wire = encode_frame(frame(1)) + encode_frame(frame(2))[:17] + encode_frame(frame(3))
    decoder = FrameDecoder()
    out = decoder.feed(wire)
    assert [r.frame.seq for r in out] == [1, 3]
    s = decoder.stats
    assert (s.frames_corrupt, s.frames_dropped, s.resyncs, s.bytes_discarded) == (1, 1, 1, 17)


def test_truncated_frame_at_the_end_waits_for_more():
    decoder = FrameDecoder()
    wire = stream([frame(1), frame(2)])
    assert [r.frame.seq for r in decoder.feed(wire[:40])] == [1]
    assert decoder.buffered == 15
    assert [r.frame.seq for r in decoder.feed(wire[40:])] == [2]
    assert decoder.stats.bytes_discarded == 0


def test_sync_word_inside_payload_is_not_a_frame_start():
    f = Frame(seq=0x5AA5, tick_us=0xA55AA55A, counts=(0x5AA5A55A, -1, 0x0000A55A), status=0)
    wire = stream([f, frame(0x5AA6)])
    assert wire[2:].count(SYNC) >= 3
    decoder = FrameDecoder()
    out = decoder.feed(wire)
    assert [r.frame for r in out] == [f, frame(0x5AA6)]
    assert decoder.stats.bytes_discarded == 0 and decoder.stats.frames_corrupt == 0


def test_resync_inside_a_frame_with_sync_in_payload():
    """Joining mid-frame, a fake sync in the payload fails its CRC; the real next frame wins."""
    f = Frame(seq=7, tick_us=0, counts=(0x5AA5 << 8, 0, 0), status=0)
    wire = encode_frame(f)[5:] + encode_frame(frame(8))
    decoder = FrameDecoder()
    out = decoder.feed(wire)
    assert [r.frame.seq for r in out] == [8]
    assert decoder.stats.frames_corrupt == 1
    assert decoder.stats.bytes_discarded == FRAME_SIZE - 5
    assert decoder.stats.resyncs == 1


def test_malformed_frame_is_counted_and_not_delivered():
    decoder = FrameDecoder()
    out = decoder.feed(stream([frame(1), frame(2, status=0x20), frame(3)]))
    assert [r.frame.seq for r in out] == [1, 3]
    s = decoder.stats
    assert (s.frames_ok, s.frames_malformed, s.frames_corrupt, s.frames_dropped) == (2, 1, 0, 1)
    assert s.bytes_discarded == 0


def test_status_fault_frames_are_delivered_with_their_bits():
    decoder = FrameDecoder()
    out = decoder.feed(stream([frame(1, status=int(Status.SELF_TEST_FAULT))]))
    assert out[0].frame.status == 0x80


def test_partial_sync_byte_at_the_end_is_kept():
    decoder = FrameDecoder()
    wire = encode_frame(frame(1))
    assert decoder.feed(b'xyz' + wire[:1]) == []
    assert decoder.buffered == 1 and decoder.stats.bytes_discarded == 3
    assert [r.frame.seq for r in decoder.feed(wire[1:])] == [1]


def test_reset_sequence_forgets_the_last_frame_and_the_buffer():
    decoder = FrameDecoder()
    decoder.feed(stream([frame(1)]) + encode_frame(frame(2))[:10])
    decoder.reset_sequence()
    out = decoder.feed(stream([frame(500)]))
    assert out[0].continuous
    assert decoder.stats.frames_dropped == 0
    assert decoder.stats.bytes_discarded == 10


def test_iter_frames_reads_a_file_like_stream_to_its_end():
    wire = b'junk' + stream([frame(i) for i in range(10)]) + encode_frame(frame(10))[:7]
    decoder = FrameDecoder()
    out = list(iter_frames(io.BytesIO(wire), decoder, chunk_size=13))
    assert [r.frame.seq for r in out] == list(range(10))
    assert decoder.stats.bytes_discarded == 4 and decoder.buffered == 7
    with pytest.raises(ValueError, match='chunk_size must be positive, got 0'):
        next(iter_frames(io.BytesIO(wire), chunk_size=0))
