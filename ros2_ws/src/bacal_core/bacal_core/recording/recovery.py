"""Scan one MCAP file record by record, whole or cut short by a writer that died.

A file without summary and footer (the recorder was killed) is read up to its last complete
record: the messages of every complete chunk come back and one warning per file says how many
bytes were lost where. A chunk whose CRC or compression is broken is skipped with a warning
naming the log times it held. Everything a scan finds goes into its ``FileScan``.
"""

from dataclasses import dataclass, field
import heapq
import io
from pathlib import Path
import struct
from typing import Any, Callable, IO, Iterator

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import get_chunk_data_stream

from bacal_core.recording.errors import BagFormatError, BagNotFoundError

MCAP_MAGIC = b'\x89MCAP0\r\n'


@dataclass
class FileScan:
    """What a scan of one MCAP file found: schemas, channels, metadata, counts, times, damage."""

    path: Path
    profile: str = ''
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    first_ns: int | None = None
    last_ns: int | None = None
    complete: bool = False
    lost_bytes: int = 0
    warnings: list[str] = field(default_factory=list)


def check_magic(path: Path) -> None:
    """Reject files that are not MCAP (a prefix of the magic counts as a truncated MCAP).

    Raises
    ------
    BagNotFoundError
        When the file cannot be read.
    BagFormatError
        When it does not start with the MCAP magic.
    """
    try:
        with open(path, 'rb') as f:
            head = f.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise BagNotFoundError(path, f'cannot read ({exc.strerror})') from None
    if head != MCAP_MAGIC[:len(head)]:
        raise BagFormatError(path, f'not an MCAP file (starts with {head!r}, expected '
                             f'{MCAP_MAGIC!r})')


def file_messages(scan: FileScan, wanted: set[str] | None,
                  count_only: bool = False) -> Iterator[Message]:
    """Yield the messages of one MCAP file in log-time order, recording damage in ``scan``.

    Chunks are decoded one at a time. A first pass over the record headers only (seeking past
    the bodies) gives the start time of every chunk, so a heap releases a message as soon as
    no chunk still to come can hold an earlier one: exact order, memory of about one chunk
    when the writer's chunks follow time order.

    Parameters
    ----------
    scan : FileScan
        The file to read; its schemas, channels, counts and warnings are filled in.
    wanted : set of str or None
        Topics to yield (all when None); every message is still counted.
    count_only : bool
        Count the messages per channel and yield none.
    """
    starts = [] if count_only else [t for _, t in _data_start_times(scan.path)]
    later_min = starts[:]
    for k in range(len(later_min) - 2, -1, -1):
        later_min[k] = min(later_min[k], later_min[k + 1])
    _load_summary(scan)
    unknown: dict[int, int] = {}
    heap: list[tuple[int, int, Message]] = []
    seq = 0
    item = 0
    for rec in top_level_records(scan):
        if not isinstance(rec, (Chunk, Message)):
            records = [rec]
        else:
            bound = later_min[item] if item < len(later_min) else -1
            item += 1
            while heap and heap[0][0] <= bound:
                yield heapq.heappop(heap)[2]
            if isinstance(rec, Message):
                records = [rec]
            else:
                try:
                    taken = _chunk_messages(scan, rec, wanted, count_only, unknown)
                except Exception as exc:  # noqa: B902 - zstd, lz4 and CRC errors share no base
                    scan.warnings.append(
                        f'{scan.path}: skipped a corrupt chunk ({type(exc).__name__}: {exc}); '
                        f'its messages between log times {rec.message_start_time} and '
                        f'{rec.message_end_time} ns are lost')
                    continue
                for r in taken:
                    heapq.heappush(heap, (r.log_time, seq, r))
                    seq += 1
                continue
        for r in records:
            if isinstance(r, Schema):
                scan.schemas[r.id] = r
            elif isinstance(r, Channel):
                scan.channels[r.id] = r
            elif isinstance(r, Message):
                channel = scan.channels.get(r.channel_id)
                if channel is None:
                    unknown[r.channel_id] = unknown.get(r.channel_id, 0) + 1
                    continue
                scan.counts[r.channel_id] = scan.counts.get(r.channel_id, 0) + 1
                if scan.first_ns is None or r.log_time < scan.first_ns:
                    scan.first_ns = r.log_time
                if scan.last_ns is None or r.log_time > scan.last_ns:
                    scan.last_ns = r.log_time
                if count_only or (wanted is not None and channel.topic not in wanted):
                    continue
                heapq.heappush(heap, (r.log_time, seq, r))
                seq += 1
    while heap:
        yield heapq.heappop(heap)[2]
    for cid, n in sorted(unknown.items()):
        scan.warnings.append(f'{scan.path}: skipped {n} messages of channel id {cid}, whose '
                             'channel record is lost')


def _chunk_messages(scan: FileScan, chunk: Chunk, wanted: set[str] | None, count_only: bool,
                    unknown: dict[int, int]) -> list[Message]:
    """Read one chunk into ``scan`` (schemas, channels, counts, times); return its wanted messages.

    The same records as ``breakup_chunk`` with its CRC check, but a message of a topic not
    wanted is only counted, never built; nothing reaches ``scan`` unless the whole chunk reads.
    """
    stream, size = get_chunk_data_stream(chunk, validate_crc=True)
    data = stream.read(size)
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}
    counts: dict[int, int] = {}
    missing: dict[int, int] = {}
    take: dict[int, bool] = {}
    out: list[Message] = []
    first = last = None
    offset = 0
    unpack_record, unpack_message = _RECORD.unpack_from, _MESSAGE.unpack_from
    while offset < size:
        opcode, length = unpack_record(data, offset)
        body = offset + 9
        offset = body + length
        if offset > size:
            raise McapError(f'chunk record (opcode 0x{opcode:02x}) runs past the chunk end')
        if opcode == Opcode.MESSAGE:
            if length < _MESSAGE.size:
                raise McapError(f'message record of {length} bytes, shorter than its header')
            channel_id, sequence, log_time, publish_time = unpack_message(data, body)
            wanted_here = take.get(channel_id)
            if wanted_here is None:
                channel = channels.get(channel_id) or scan.channels.get(channel_id)
                if channel is None:
                    missing[channel_id] = missing.get(channel_id, 0) + 1
                    continue
                wanted_here = take[channel_id] = not count_only and (
                    wanted is None or channel.topic in wanted)
            counts[channel_id] = counts.get(channel_id, 0) + 1
            if first is None or log_time < first:
                first = log_time
            if last is None or log_time > last:
                last = log_time
            if wanted_here:
                out.append(Message(channel_id=channel_id, sequence=sequence, log_time=log_time,
                                   publish_time=publish_time, data=data[body + 22:offset]))
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            record = ReadDataStream(io.BytesIO(data[body:offset]))
            if opcode == Opcode.SCHEMA:
                schema = Schema.read(record)
                schemas[schema.id] = schema
            else:
                channel = Channel.read(record)
                channels[channel.id] = channel
                take.pop(channel.id, None)
    scan.schemas.update(schemas)
    scan.channels.update(channels)
    for channel_id, n in counts.items():
        scan.counts[channel_id] = scan.counts.get(channel_id, 0) + n
    for channel_id, n in missing.items():
        unknown[channel_id] = unknown.get(channel_id, 0) + n
    if first is not None and (scan.first_ns is None or first < scan.first_ns):
        scan.first_ns = first
    if last is not None and (scan.last_ns is None or last > scan.last_ns):
        scan.last_ns = last
    return out


_RECORD = struct.Struct('<BQ')
_MESSAGE = struct.Struct('<HIQQ')


def _load_summary(scan: FileScan) -> None:
    """Take schemas and channels from the summary section, when the file has a whole one.

    A chunk lost to corruption then only costs its own messages, not the channels it defined.
    """
    try:
        with open(scan.path, 'rb') as f:
            summary = make_reader(f).get_summary()
    except Exception:  # noqa: B902 - any damage just means there is no usable summary
        return
    if summary is not None:
        scan.schemas.update(summary.schemas)
        scan.channels.update(summary.channels)


def _frames(f: IO[bytes], size: int) -> Iterator[tuple[int, int, int]]:
    """Yield ``(offset, opcode, length)`` of each whole top-level record after the magic.

    The file is left at the record body; the caller reads or skips it. A record that does
    not fit in the file raises ``_Truncated`` with its offset.
    """
    offset = f.seek(len(MCAP_MAGIC))
    while True:
        f.seek(offset)
        prefix = f.read(9)
        if not prefix:
            return
        if len(prefix) < 9:
            raise _Truncated(offset, 'ends inside a record header')
        opcode, length = struct.unpack('<BQ', prefix)
        if length > size - offset - 9:
            raise _Truncated(offset, f'ends inside a record (opcode 0x{opcode:02x}, {length} '
                             'bytes announced)')
        yield offset, opcode, length
        offset += 9 + length


class _Truncated(Exception):
    """A record runs past the end of the file; ``offset`` is where that record starts."""

    def __init__(self, offset: int, problem: str) -> None:
        super().__init__(problem)
        self.offset = offset
        self.problem = problem


def _data_start_times(path: Path) -> list[tuple[int, int]]:
    """Return ``(offset, start log time)`` of each chunk and top-level message, headers only."""
    out: list[tuple[int, int]] = []
    size = path.stat().st_size
    with open(path, 'rb') as f:
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            return out
        try:
            for offset, opcode, length in _frames(f, size):
                if opcode == Opcode.CHUNK and length >= 8:
                    out.append((offset, struct.unpack('<Q', f.read(8))[0]))
                elif opcode == Opcode.MESSAGE and length >= 14:
                    out.append((offset, struct.unpack('<HIQ', f.read(14))[2]))
                elif opcode == Opcode.FOOTER:
                    break
        except _Truncated:
            pass
    return out


_RECORD_READERS: dict[int, Callable[[ReadDataStream, int], Any]] = {
    Opcode.HEADER: lambda s, n: Header.read(s),
    Opcode.SCHEMA: lambda s, n: Schema.read(s),
    Opcode.CHANNEL: lambda s, n: Channel.read(s),
    Opcode.MESSAGE: lambda s, n: Message.read(s, n),
    Opcode.CHUNK: lambda s, n: Chunk.read(s),
    Opcode.METADATA: lambda s, n: Metadata.read(s),
    Opcode.FOOTER: lambda s, n: Footer.read(s),
}


def top_level_records(scan: FileScan) -> Iterator[Any]:
    """Yield the top-level records of an MCAP file up to its footer or its last whole record."""
    path = scan.path
    size = path.stat().st_size
    with open(path, 'rb') as f:
        head = f.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            scan.lost_bytes = size
            scan.warnings.append(f'{path}: truncated inside the MCAP magic ({size} bytes); '
                                 'no messages')
            return
        offset, problem = size, 'ends without a footer'
        try:
            for offset, opcode, length in _frames(f, size):
                reader = _RECORD_READERS.get(opcode)
                if reader is None:
                    continue
                body = f.read(length)
                try:
                    rec = reader(ReadDataStream(io.BytesIO(body)), length)
                except (McapError, struct.error, ValueError, UnicodeDecodeError) as exc:
                    problem = (f'has an unreadable record (opcode 0x{opcode:02x}: '
                               f'{type(exc).__name__}: {exc})')
                    break
                if isinstance(rec, Header):
                    scan.profile = rec.profile
                elif isinstance(rec, Metadata):
                    scan.metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Footer):
                    tail = f.read(len(MCAP_MAGIC))
                    if tail == MCAP_MAGIC:
                        scan.complete = True
                        return
                    offset, problem = size - len(tail), 'ends inside the closing MCAP magic'
                    break
                else:
                    yield rec
            else:
                offset = size
        except _Truncated as end:
            offset, problem = end.offset, end.problem
        scan.lost_bytes = size - offset
        scan.warnings.append(
            f'{path}: {problem} at byte {offset} of {size} (writer died?); read every complete '
            f'record before it, lost {size - offset} bytes (an unfinished chunk holds the '
            'last seconds of messages)')
