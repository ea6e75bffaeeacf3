"""Tests of recovery: a file cut anywhere or with a corrupt chunk reads its complete chunks."""

from pathlib import Path
import sys

from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import breakup_chunk, StreamReader
import pytest

from bacal_core.recording.reader import Bag

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bag_checks import write_recording  # noqa: E402, I100


@pytest.fixture(scope='module')
def recording(tmp_path_factory) -> tuple[Path, list[tuple]]:
    directory = tmp_path_factory.mktemp('rec') / 'run'
    return directory, write_recording(directory)


def chunk_layout(path: Path) -> list[tuple[int, int]]:
    """Return (end offset, message count) of each chunk of a complete MCAP file."""
    out = []
    with open(path, 'rb') as f:
        for index in make_reader(f).get_summary().chunk_indexes:
            f.seek(index.chunk_start_offset)
            chunk = next(StreamReader(f, skip_magic=True, emit_chunks=True).records)
            n = sum(isinstance(r, Message) for r in breakup_chunk(chunk))
            out.append((index.chunk_start_offset + index.chunk_length, n))
    return out


def test_truncated_file_reads_every_complete_chunk(recording, tmp_path):
    directory, written = recording
    source = directory / f'{directory.name}_0.mcap'
    data = source.read_bytes()
    layout = chunk_layout(source)
    assert sum(n for _, n in layout) == len(written)
    assert len({n for _, n in layout}) >= 1 and len(layout) > 5
    cut_file = tmp_path / 'cut.mcap'
    # every byte of the head, of the footer and the closing magic, and a spread in between
    offsets = sorted(set(list(range(0, 64)) + list(range(64, len(data), 97))
                         + list(range(len(data) - 40, len(data)))
                         + [e - 1 for e, _ in layout] + [e for e, _ in layout]))
    boundaries = {e for e, _ in layout}
    for cut in offsets:
        cut_file.write_bytes(data[:cut])
        with Bag(cut_file) as b:
            got = [(r.topic, r.log_time_ns, r.data) for r in b.raw_messages()]
            if cut in boundaries:
                assert len(list(b.messages())) == len(got)
            warnings = list(b.warnings)
            lost = b.lost_bytes
        expected = sum(n for end, n in layout if end <= cut)
        assert len(got) == expected, f'cut at byte {cut}'
        assert got == [(t, ts, d) for t, ts, _, d in written[:expected]]
        assert len(warnings) == 1, f'cut at byte {cut}: {warnings}'
        assert f'of {cut} ' in warnings[0] or 'inside the MCAP magic' in warnings[0]
        assert 0 <= lost <= cut


def test_truncated_file_warning_counts_the_loss(recording, tmp_path):
    directory, written = recording
    data = (directory / f'{directory.name}_0.mcap').read_bytes()
    cut = tmp_path / 'dead.mcap'
    cut.write_bytes(data[:len(data) // 2])
    with Bag(cut) as b:
        n = len(list(b.messages()))
        assert 0 < n < len(written)
        assert b.lost_bytes > 0
        assert f'lost {b.lost_bytes} bytes' in b.warnings[0]
        assert b.metadata['software_version'] == 'test-1'
        assert '/bacal/run/face' in b.topics


@pytest.mark.parametrize('which', [0, 3])
def test_corrupt_chunk_is_skipped_with_a_warning(tmp_path, which):
    directory = tmp_path / 'rec'
    written = write_recording(directory, n=100, flush_every=10)
    path = directory / f'{directory.name}_0.mcap'
    layout = chunk_layout(path)
    data = bytearray(path.read_bytes())
    end, count = layout[which]
    data[end - 10] ^= 0xFF
    path.write_bytes(bytes(data))
    with Bag(path) as b:
        got = list(b.messages())
        assert len(got) == len(written) - count
        assert len(b.warnings) == 1
        assert 'corrupt chunk' in b.warnings[0]
