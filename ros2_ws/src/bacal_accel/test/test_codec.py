"""The dialect-independent accelerometer link: frame values, errors and the dialect registry."""

import pytest

from bacal_accel import codec
from bacal_accel.codec import (AccelCodec, check_scale, ChecksumError, DialectError, FieldError,
                               Frame, get_dialect, LengthError, MalformedError, ProtocolError,
                               Received, register_dialect, StreamDecoder, SyncError)
from bacal_accel.frame1 import decode_frame, encode_frame, FrameDecoder


@pytest.mark.parametrize('kwargs, match', [
    ({'seq': -1}, r'seq=-1 is outside 0\.\.inf'),
    ({'seq': 1.0}, r'seq must be an int, got 1\.0'),
    ({'tick_us': -5}, r'tick_us=-5 is outside 0\.\.inf'),
    ({'counts': (0, 0)}, r'counts must be a tuple of 3 ints, got \(0, 0\)'),
    ({'counts': [0, 0, 0]}, r'counts must be a tuple of 3 ints, got \[0, 0, 0\]'),
    ({'counts': (0, 0, 1.5)}, r'counts\[z\] must be an int, got 1\.5'),
    ({'counts': (True, 0, 0)}, r'counts\[x\] must be an int, got True'),
    ({'status': 256}, r'status=256 is outside 0\.\.255'),
    ({'temperature_c': float('nan')}, r'temperature_c must be a finite number of degC, got nan'),
    ({'temperature_c': '25'}, r"temperature_c must be a finite number of degC, got '25'"),
])
def test_frame_field_failures_name_the_field_and_value(kwargs, match):
    with pytest.raises(FieldError, match=match):
        Frame(**({'seq': 0, 'tick_us': 0, 'counts': (0, 0, 0)} | kwargs))


@pytest.mark.parametrize('value', [0.0, -1e-7, float('inf'), float('nan'), '1e-7'])
def test_check_scale_refuses_what_is_not_a_positive_finite_number(value):
    with pytest.raises(ValueError, match=r'scale_mps2_per_lsb must be positive and finite, got'):
        check_scale(value)


def test_every_protocol_error_is_a_value_error():
    for error in (FieldError, LengthError, SyncError, ChecksumError, MalformedError,
                  DialectError):
        assert issubclass(error, ProtocolError) and issubclass(error, ValueError)


def test_unknown_dialect_lists_the_known_ones():
    with pytest.raises(DialectError,
                       match=r"protocol 'nope/9' is not a known accelerometer dialect "
                             r'\(known: bacal-frame/1\)'):
        get_dialect('nope/9')


def test_a_codec_without_a_name_is_refused():
    class Nameless(AccelCodec):
        frame_size = 4

        def encode(self, frame: Frame) -> bytes:
            return b''

        def decode(self, data: bytes) -> Frame:
            raise LengthError('never')

        def decoder(self) -> StreamDecoder:
            return FrameDecoder()

    with pytest.raises(DialectError, match=r'codec_class Nameless has no name'):
        register_dialect(Nameless)


def test_a_codec_without_a_frame_size_is_refused():
    class Sizeless(AccelCodec):
        name = 'test-sizeless/1'

        def encode(self, frame: Frame) -> bytes:
            return b''

        def decode(self, data: bytes) -> Frame:
            raise LengthError('never')

        def decoder(self) -> StreamDecoder:
            return FrameDecoder()

    with pytest.raises(DialectError, match=r'Sizeless has frame_size=0, expected at least 1'):
        register_dialect(Sizeless)
    assert 'test-sizeless/1' not in codec.dialect_names()


def test_a_registered_dialect_is_found_by_name(monkeypatch):
    monkeypatch.setattr(codec.DIALECTS, 'registered', dict(codec.DIALECTS.registered))

    @register_dialect
    class Echo(AccelCodec):
        name = 'test-echo/1'
        frame_size = 25

        def encode(self, frame: Frame) -> bytes:
            return encode_frame(frame)

        def decode(self, data: bytes) -> Frame:
            return decode_frame(data)

        def decoder(self) -> StreamDecoder:
            return FrameDecoder()

    assert codec.dialect_names() == ['bacal-frame/1', 'test-echo/1']
    chosen = get_dialect('test-echo/1')
    assert isinstance(chosen, Echo)
    f = Frame(seq=3, tick_us=30, counts=(1, 2, 3), temperature_c=21.5)
    assert chosen.decode(chosen.encode(f)) == f


def test_a_received_frame_is_continuous_without_gap_or_jump():
    f = Frame(seq=1, tick_us=0, counts=(0, 0, 0))
    assert Received(f, 0).continuous
    assert not Received(f, 2).continuous
    assert not Received(f, 0, seq_jump=True).continuous
