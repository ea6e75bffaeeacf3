"""Read and write rosbag2 recordings (metadata.yaml + MCAP, profile ``ros2``, CDR messages).

Pure module (no rclpy): it works on the bytes of the files. Decoding uses the ``ros2msg``
schema stored in the recording itself (mcap-ros2-support), so a recording decodes without the
ROS packages that produced it, whichever recorder wrote it (bacal's, ``ros2 bag record``, the
``rosbags`` writer).

Reading API (stable; the replay tool and ``play`` build on it)::

    with Bag(path) as bag:                  # a rosbag2 directory or a bare .mcap file
        bag.path                            # Path given
        bag.files                           # [Path] of the .mcap files, in recording order
        bag.info                            # dict: rosbag2_bagfile_information of metadata.yaml,
                                            #   None when there is none (writer died)
        bag.topics                          # {name: TopicInfo}: name, type_name,
                                            #   serialization_format, offered_qos_profiles
                                            #   (tuple of v9 dicts), type_description_hash,
                                            #   message_count; .transient_local
        bag.metadata                        # {key: str}: metadata.yaml custom_data merged with
                                            #   the MCAP metadata record 'bacal'; the recorder
                                            #   stores software_version, recorder, started_utc,
                                            #   stand_parameters (the YAML text),
                                            #   stand_params_file and scenario (when given)
        bag.mcap_metadata                   # {record name: {key: str}} of every MCAP metadata
        for topic, log_time_ns, msg in bag.messages(topics=None):
            ...                             # decoded messages in log-time order
        for raw in bag.raw_messages(topics=None):
            raw.topic, raw.log_time_ns, raw.publish_time_ns, raw.type_name, raw.data  # CDR bytes
        bag.warnings                        # [str]: what was lost (truncated tail, bad CRC)
        bag.lost_bytes                      # bytes of incomplete records skipped at file ends

    read_messages(path, topics=None)        # shorthand: list of (topic, log_time_ns, msg)

A file whose writer died (no summary, no footer) is read up to its last complete record: every
message of the complete chunks is returned and one warning per damaged file says how many bytes
were lost where. Errors are ``BagError`` subclasses whose message names the path and the
problem: ``BagNotFoundError`` (nothing there), ``BagFormatError`` (not MCAP / not a readable
rosbag2 directory / unsupported storage or compression), ``BagDecodeError`` (a message cannot be
decoded with its schema).

Writing API (used by the recorder node)::

    writer = BagWriter(directory, chunk_size=..., custom_data={...})
    writer.add_topic(name, type_name, offered_qos_profiles=[qos_dict, ...])
    writer.write(name, log_time_ns, cdr_bytes)
    writer.flush()                          # close the open chunk, push it to the OS
    writer.close()                          # summary, footer, metadata.yaml

``message_definition(type_name)`` builds the concatenated ``.msg`` text exactly the way rosbag2
does, and ``type_description_hash(type_name)`` reads the RIHS01 hash, both from the installed
interface files (ament index).
"""

from dataclasses import dataclass, field
import heapq
import io
import json
import logging
import os
from pathlib import Path
import re
import struct
import time
from typing import Any, Callable, IO, Iterable, Iterator, NamedTuple, Optional, Union

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory
import yaml

LOG = logging.getLogger('bacal_core.recording.bag')

MCAP_MAGIC = b'\x89MCAP0\r\n'
METADATA_FILE = 'metadata.yaml'
ROSBAG2_VERSION = 9
ROS_DISTRO = 'jazzy'
BACAL_METADATA_RECORD = 'bacal'
SEPARATOR = '=' * 80 + '\n'
INFINITE_DURATION = {'sec': 9223372036, 'nsec': 854775807}

PathLike = Union[str, 'os.PathLike[str]']


class BagError(ValueError):
    """A recording cannot be opened or read; the message names the path and the problem."""

    def __init__(self, path: PathLike, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f'{path}: {problem}')


class BagNotFoundError(BagError):
    """The path does not exist or holds no recording."""


class BagFormatError(BagError):
    """The file is not MCAP, or the directory is not a readable rosbag2 recording."""


class BagDecodeError(BagError):
    """A message cannot be decoded with the schema stored for its topic."""


@dataclass(frozen=True)
class TopicInfo:
    """One recorded topic as rosbag2 describes it.

    ``offered_qos_profiles`` is a list of dicts in the rosbag2 Jazzy (version 9) form: history,
    depth, reliability, durability (lower-case names), deadline/lifespan/
    liveliness_lease_duration as ``{sec, nsec}``, liveliness, avoid_ros_namespace_conventions.
    """

    name: str
    type_name: str
    serialization_format: str = 'cdr'
    offered_qos_profiles: tuple[dict, ...] = ()
    type_description_hash: str = ''
    message_count: int = 0

    @property
    def transient_local(self) -> bool:
        """Tell whether any recorded publisher offered transient-local durability."""
        return any(q.get('durability') == 'transient_local' for q in self.offered_qos_profiles)


class RawMessage(NamedTuple):
    """One recorded message, undecoded (CDR bytes as received)."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    type_name: str
    data: bytes


@dataclass
class _FileScan:
    """What a scan of one MCAP file found (schemas, channels, metadata, damage)."""

    path: Path
    profile: str = ''
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    complete: bool = False
    lost_bytes: int = 0
    warnings: list[str] = field(default_factory=list)


def _parse_qos_profiles(path: PathLike, topic: str, value: Any) -> tuple[dict, ...]:
    """Normalise offered_qos_profiles (v9 list, or v4-v8 YAML string) to a tuple of dicts."""
    if value is None or value == '':
        return ()
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise BagFormatError(path, f'topic {topic}: offered_qos_profiles is not YAML '
                                 f'({exc})') from None
        if value is None:
            return ()
    if not isinstance(value, list) or not all(isinstance(q, dict) for q in value):
        raise BagFormatError(path, f'topic {topic}: offered_qos_profiles must be a list of '
                             f'mappings, got {value!r}')
    numeric = {'history': {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'},
               'reliability': {0: 'system_default', 1: 'reliable', 2: 'best_effort',
                               3: 'unknown', 4: 'best_available'},
               'durability': {0: 'system_default', 1: 'transient_local', 2: 'volatile',
                              3: 'unknown', 4: 'best_available'},
               'liveliness': {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic',
                              4: 'unknown', 5: 'best_available'}}
    out = []
    for q in value:
        q = dict(q)
        for key, names in numeric.items():
            if isinstance(q.get(key), int):
                q[key] = names.get(q[key], 'unknown')
        out.append(q)
    return tuple(out)


def _read_info(directory: Path) -> Optional[dict]:
    """Parse metadata.yaml of a rosbag2 directory; None when the file is absent."""
    meta = directory / METADATA_FILE
    if not meta.exists():
        return None
    try:
        doc = yaml.safe_load(meta.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise BagFormatError(meta, f'not valid YAML ({exc})') from None
    if not isinstance(doc, dict) or not isinstance(doc.get('rosbag2_bagfile_information'),
                                                   dict):
        raise BagFormatError(meta, 'no rosbag2_bagfile_information mapping')
    info = doc['rosbag2_bagfile_information']
    storage = info.get('storage_identifier')
    if storage != 'mcap':
        raise BagFormatError(meta, f'storage_identifier {storage!r} is not supported (only '
                             "'mcap'; convert the recording with rosbags-convert)")
    if info.get('compression_mode') == 'file':
        raise BagFormatError(meta, 'file-compressed recordings are not supported; '
                             'decompress the .mcap files first')
    return info


class Bag:
    """A rosbag2 recording (directory) or a bare MCAP file, opened for reading.

    Parameters
    ----------
    path : str or os.PathLike
        A rosbag2 directory (``metadata.yaml`` + ``.mcap`` files; without ``metadata.yaml``
        every ``*.mcap`` in it is read, in name order) or a single ``.mcap`` file.

    Raises
    ------
    BagNotFoundError
        When ``path`` does not exist or a directory holds no ``.mcap`` file.
    BagFormatError
        When a file is not MCAP or metadata.yaml is unreadable or names another storage.
    """

    def __init__(self, path: PathLike) -> None:
        self.path = Path(path)
        self.info: Optional[dict] = None
        self.warnings: list[str] = []
        self._scans: Optional[list[_FileScan]] = None
        self._light: Optional[list[_FileScan]] = None
        self._decoders: dict[tuple[str, bytes], Callable[[bytes], Any]] = {}
        if not self.path.exists():
            raise BagNotFoundError(self.path, 'no such file or directory')
        if self.path.is_dir():
            self.info = _read_info(self.path)
            if self.info is not None:
                names = self.info.get('relative_file_paths') or []
                if not isinstance(names, list) or not names:
                    raise BagFormatError(self.path / METADATA_FILE,
                                         'relative_file_paths is empty or not a list')
                self.files = [self.path / str(n) for n in names]
                missing = [str(f) for f in self.files if not f.is_file()]
                if missing:
                    raise BagNotFoundError(self.path, 'metadata.yaml lists missing files: '
                                           + ', '.join(missing))
            else:
                self.files = sorted(self.path.glob('*.mcap'))
                if not self.files:
                    raise BagNotFoundError(self.path, 'directory holds neither metadata.yaml '
                                           'nor any .mcap file')
        else:
            self.files = [self.path]
        for f in self.files:
            _check_magic(f)

    def __enter__(self) -> 'Bag':
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Release cached decoders (files are opened per pass, nothing else is held)."""
        self._decoders.clear()

    # -- metadata ---------------------------------------------------------------------------

    def _scan(self) -> list[_FileScan]:
        """Scan every file once, chunks decompressed (channels, per-channel counts)."""
        if self._scans is None:
            self._scans = []
            for f in self.files:
                scan = _FileScan(f)
                for _ in _iter_file(scan, None, count_only=True):
                    pass
                self._scans.append(scan)
                self._add_warnings(scan)
        return self._scans

    def _top_level(self) -> list[_FileScan]:
        """Scan the top-level records only (metadata, damage): no chunk is decompressed."""
        if self._scans is not None:
            return self._scans
        if self._light is None:
            self._light = []
            for f in self.files:
                scan = _FileScan(f)
                for _ in _records(scan):
                    pass
                self._light.append(scan)
                self._add_warnings(scan)
        return self._light

    def _add_warnings(self, scan: _FileScan) -> None:
        for w in scan.warnings:
            if w not in self.warnings:
                self.warnings.append(w)
                LOG.warning(w)

    @property
    def lost_bytes(self) -> int:
        """Bytes of incomplete records skipped at the ends of the files."""
        return sum(s.lost_bytes for s in self._top_level())

    @property
    def mcap_metadata(self) -> dict[str, dict[str, str]]:
        """Every MCAP metadata record, by name (later files override earlier ones)."""
        out: dict[str, dict[str, str]] = {}
        for s in self._top_level():
            for name, values in s.metadata.items():
                out.setdefault(name, {}).update(values)
        return out

    @property
    def custom_data(self) -> dict[str, str]:
        """The custom_data of metadata.yaml ({} when absent)."""
        data = (self.info or {}).get('custom_data') or {}
        if not isinstance(data, dict):
            raise BagFormatError(self.path / METADATA_FILE,
                                 f'custom_data must be a mapping, got {data!r}')
        return {str(k): str(v) for k, v in data.items()}

    @property
    def metadata(self) -> dict[str, str]:
        """Recording metadata: custom_data merged with the MCAP 'bacal' metadata record."""
        out = self.custom_data
        out.update(self.mcap_metadata.get(BACAL_METADATA_RECORD, {}))
        return out

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Recorded topics by name (from metadata.yaml when present, else from the MCAP)."""
        if self.info is not None and self.info.get('topics_with_message_count') is not None:
            return self._topics_from_info()
        out: dict[str, TopicInfo] = {}
        for s in self._scan():
            for cid, ch in s.channels.items():
                schema = s.schemas.get(ch.schema_id)
                qos = _parse_qos_profiles(s.path, ch.topic,
                                          ch.metadata.get('offered_qos_profiles', ''))
                prev = out.get(ch.topic)
                count = s.counts.get(cid, 0) + (prev.message_count if prev else 0)
                out[ch.topic] = TopicInfo(
                    name=ch.topic, type_name=_ros_type(schema.name if schema else ''),
                    serialization_format=ch.message_encoding, offered_qos_profiles=qos,
                    type_description_hash=ch.metadata.get('topic_type_hash', ''),
                    message_count=count)
        return out

    def _topics_from_info(self) -> dict[str, TopicInfo]:
        assert self.info is not None
        where = self.path / METADATA_FILE
        out = {}
        entries = self.info['topics_with_message_count']
        if not isinstance(entries, list):
            raise BagFormatError(where, 'topics_with_message_count must be a list')
        for entry in entries:
            meta = entry.get('topic_metadata') if isinstance(entry, dict) else None
            if not isinstance(meta, dict) or 'name' not in meta or 'type' not in meta:
                raise BagFormatError(where, f'topic entry without name/type: {entry!r}')
            out[meta['name']] = TopicInfo(
                name=meta['name'], type_name=meta['type'],
                serialization_format=meta.get('serialization_format', 'cdr'),
                offered_qos_profiles=_parse_qos_profiles(where, meta['name'],
                                                         meta.get('offered_qos_profiles')),
                type_description_hash=meta.get('type_description_hash', '') or '',
                message_count=int(entry.get('message_count', 0)))
        return out

    # -- messages ---------------------------------------------------------------------------

    def raw_messages(self, topics: Optional[Iterable[str]] = None) -> Iterator[RawMessage]:
        """Iterate the undecoded messages of every file in log-time order.

        Parameters
        ----------
        topics : iterable of str, optional
            Only these topics (all when None).

        Yields
        ------
        RawMessage
            Ties in log time keep the recorded order.
        """
        for raw, _, _ in self._raw_with_schema(topics):
            yield raw

    def messages(self, topics: Optional[Iterable[str]] = None
                 ) -> Iterator[tuple[str, int, Any]]:
        """Iterate ``(topic, log_time_ns, message)`` decoded, in log-time order.

        The message objects have the field names of the ROS message (``msg.header.stamp.sec``,
        ``msg.position[0]``); sequences and fixed arrays decode as lists.

        Raises
        ------
        BagDecodeError
            When a message does not decode with its topic's schema (names topic, type, time).
        """
        for raw in self._raw_with_schema(topics):
            msg, schema, encoding = raw
            decoder = self._decoder(msg, schema, encoding)
            try:
                decoded = decoder(msg.data)
            except Exception as exc:  # noqa: B902 - the decoder raises bare struct/index errors
                raise BagDecodeError(self.path, f'topic {msg.topic} ({msg.type_name}) message at '
                                     f'log time {msg.log_time_ns} ns does not decode: '
                                     f'{type(exc).__name__}: {exc}') from None
            yield msg.topic, msg.log_time_ns, decoded

    def _raw_with_schema(self, topics: Optional[Iterable[str]]
                         ) -> Iterator[tuple[RawMessage, Optional[Schema], str]]:
        wanted = None if topics is None else set(topics)
        compressed = (self.info or {}).get('compression_mode') == 'message'
        scans = [_FileScan(f) for f in self.files]
        streams = [_keyed(i, _iter_file(s, wanted)) for i, s in enumerate(scans)]
        for _, _, _, (scan, msg) in heapq.merge(*streams):
            channel = scan.channels[msg.channel_id]
            schema = scan.schemas.get(channel.schema_id)
            data = bytes(msg.data)
            if compressed:
                data = _zstd_decompress(scan.path, channel.topic, data)
            raw = RawMessage(channel.topic, msg.log_time, msg.publish_time,
                             _ros_type(schema.name if schema else ''), data)
            yield raw, schema, channel.message_encoding
        if self._scans is None:
            self._scans = scans
        for s in scans:
            self._add_warnings(s)

    def _decoder(self, msg: RawMessage, schema: Optional[Schema],
                 encoding: str) -> Callable[[bytes], Any]:
        if encoding != 'cdr':
            raise BagDecodeError(self.path, f'topic {msg.topic}: message encoding {encoding!r} '
                                 "is not 'cdr'")
        if schema is None or schema.encoding != 'ros2msg':
            got = 'no schema' if schema is None else f'schema encoding {schema.encoding!r}'
            raise BagDecodeError(self.path, f'topic {msg.topic} ({msg.type_name}): {got}; only '
                                 "'ros2msg' schemas decode")
        key = (schema.name, bytes(schema.data))
        decoder = self._decoders.get(key)
        if decoder is None:
            try:
                found = DecoderFactory().decoder_for('cdr', schema)
            except Exception as exc:  # noqa: B902 - the schema parser raises assorted errors
                raise BagDecodeError(self.path, f'topic {msg.topic}: schema {schema.name} does '
                                     f'not parse: {exc}') from None
            assert found is not None
            decoder = found
            self._decoders[key] = decoder
        return decoder


def read_messages(path: PathLike, topics: Optional[Iterable[str]] = None
                  ) -> list[tuple[str, int, Any]]:
    """Return every decoded ``(topic, log_time_ns, message)`` of a recording, in time order."""
    with Bag(path) as bag:
        return list(bag.messages(topics))


def _ros_type(schema_name: str) -> str:
    """Return the rosbag2 type name (``pkg/msg/Type``) of an MCAP schema name."""
    parts = schema_name.split('/')
    if len(parts) == 2:
        return f'{parts[0]}/msg/{parts[1]}'
    return schema_name


def _zstd_decompress(path: Path, topic: str, data: bytes) -> bytes:
    import zstandard
    try:
        return zstandard.ZstdDecompressor().decompress(data)
    except zstandard.ZstdError as exc:
        raise BagDecodeError(path, f'topic {topic}: message does not zstd-decompress '
                             f'({exc})') from None


def _check_magic(path: Path) -> None:
    """Reject files that are not MCAP (a prefix of the magic counts as a truncated MCAP)."""
    try:
        with open(path, 'rb') as f:
            head = f.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise BagNotFoundError(path, f'cannot read ({exc.strerror})') from None
    if head != MCAP_MAGIC[:len(head)]:
        raise BagFormatError(path, f'not an MCAP file (starts with {head!r}, expected '
                             f'{MCAP_MAGIC!r})')


_Item = tuple[_FileScan, Message]


def _keyed(index: int, items: Iterator[_Item]) -> Iterator[tuple[int, int, int, _Item]]:
    for seq, item in enumerate(items):
        yield item[1].log_time, index, seq, item


def _iter_file(scan: _FileScan, wanted: Optional[set[str]],
               count_only: bool = False) -> Iterator[_Item]:
    """Yield the messages of one MCAP file in log-time order, recording damage in ``scan``.

    Chunks are decoded one at a time. A first pass over the record headers only (seeking past
    the bodies) gives the start time of every chunk, so a heap releases a message as soon as
    no chunk still to come can hold an earlier one: exact order, memory of about one chunk
    when the writer's chunks follow time order.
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
    for rec in _records(scan):
        if not isinstance(rec, (Chunk, Message)):
            records = [rec]
        else:
            bound = later_min[item] if item < len(later_min) else -1
            item += 1
            while heap and heap[0][0] <= bound:
                yield scan, heapq.heappop(heap)[2]
            if isinstance(rec, Message):
                records = [rec]
            else:
                try:
                    records = breakup_chunk(rec, validate_crc=True)
                except Exception as exc:  # noqa: B902 - zstd, lz4 and CRC errors share no base
                    scan.warnings.append(
                        f'{scan.path}: skipped a corrupt chunk ({type(exc).__name__}: {exc}); '
                        f'its messages between log times {rec.message_start_time} and '
                        f'{rec.message_end_time} ns are lost')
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
                if count_only or (wanted is not None and channel.topic not in wanted):
                    continue
                heapq.heappush(heap, (r.log_time, seq, r))
                seq += 1
    while heap:
        yield scan, heapq.heappop(heap)[2]
    for cid, n in sorted(unknown.items()):
        scan.warnings.append(f'{scan.path}: skipped {n} messages of channel id {cid}, whose '
                             'channel record is lost')


def _load_summary(scan: _FileScan) -> None:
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


def _records(scan: _FileScan) -> Iterator[Any]:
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
                    scan.complete = True
                    return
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


# -- writing ---------------------------------------------------------------------------------

_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
               'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'}


def _split_type(type_name: str) -> tuple[str, str]:
    parts = type_name.split('/')
    if len(parts) == 3 and parts[1] == 'msg':
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise ValueError(f'type_name {type_name!r} is not pkg/msg/Type or pkg/Type')


def _interface_file(type_name: str, suffix: str) -> Path:
    from ament_index_python.packages import (get_package_share_directory,
                                             PackageNotFoundError)
    package, name = _split_type(type_name)
    try:
        share = Path(get_package_share_directory(package))
    except PackageNotFoundError:
        raise ValueError(f'type_name {type_name!r}: package {package!r} is not installed '
                         '(ament index)') from None
    path = share / 'msg' / f'{name}{suffix}'
    if not path.is_file():
        raise ValueError(f'type_name {type_name!r}: no {path}')
    return path


def message_definition(type_name: str) -> str:
    """Return the full ``ros2msg`` text of a type the way rosbag2 writes it into MCAP.

    The type's own ``.msg`` text, then for each dependency (depth first, each once, in sorted
    order per file) a line of 80 ``=``, ``MSG: pkg/Type`` and that type's ``.msg`` text.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type`` (or ``pkg/Type``).
    """
    seen: set[str] = set()

    def append(name: str) -> str:
        package, _ = _split_type(name)
        text = _interface_file(name, '.msg').read_text()
        deps = set()
        for match in _MSG_FIELD_TYPE.finditer(text):
            dep = match.group(1)
            if dep in _PRIMITIVES:
                continue
            deps.add(dep if '/' in dep else f'{package}/{dep}')
        result = text
        for dep in sorted(deps):
            if dep not in seen:
                seen.add(dep)
                result += '\n' + SEPARATOR + f'MSG: {dep}\n' + append(dep)
        return result

    return append(type_name)


def type_description_hash(type_name: str) -> str:
    """Return the RIHS01 type description hash of an installed message type."""
    package, name = _split_type(type_name)
    path = _interface_file(type_name, '.json')
    full = f'{package}/msg/{name}'
    for entry in json.loads(path.read_text()).get('type_hashes', []):
        if entry.get('type_name') == full:
            return str(entry['hash_string'])
    raise ValueError(f'type_name {type_name!r}: {path} lists no hash for {full}')


def qos_yaml(profiles: Iterable[dict]) -> str:
    """Serialise offered QoS profiles to the YAML string rosbag2 stores in MCAP channels."""
    return yaml.dump(list(profiles), Dumper=_RosbagDumper, sort_keys=False,
                     default_flow_style=False).rstrip('\n')


class _RosbagDumper(yaml.SafeDumper):
    """Indent block sequences under their key and never alias, as yaml-cpp (rosbag2) does."""

    def ignore_aliases(self, data: Any) -> bool:
        return True

    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        super().increase_indent(flow, False)


@dataclass
class _Topic:
    name: str
    type_name: str
    qos: list[dict]
    type_hash: str
    channel_id: int
    count: int = 0


class BagWriter:
    """Write a rosbag2 directory (metadata.yaml version 9 + one MCAP file) as rosbag2 does.

    Parameters
    ----------
    directory : str or os.PathLike
        The recording directory; must not exist yet (created with parents).
    chunk_size : int
        Close a chunk once it holds this many bytes (uncompressed).
    custom_data : dict of str to str, optional
        Stored as metadata.yaml ``custom_data`` and as the MCAP metadata record ``bacal``.
    library : str
        The MCAP header's library string.
    """

    def __init__(self, directory: PathLike, chunk_size: int = 256 * 1024,
                 custom_data: Optional[dict[str, str]] = None,
                 library: str = 'bacal-recorder') -> None:
        self.directory = Path(directory)
        if self.directory.exists():
            raise BagError(self.directory, 'exists already; a recording is never overwritten')
        if chunk_size < 1024:
            raise ValueError(f'chunk_size must be at least 1024 bytes, got {chunk_size}')
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self.directory.mkdir(parents=True)
        self.file_name = f'{self.directory.name}_0.mcap'
        self._stream = open(self.directory / self.file_name, 'wb')
        self._writer = Writer(self._stream, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD, enable_crcs=True,
                              enable_data_crcs=True)
        self._writer.start(profile='ros2', library=library)
        if self.custom_data:
            self._writer.add_metadata(BACAL_METADATA_RECORD, self.custom_data)
        self._stream.flush()
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._first_ns: Optional[int] = None
        self._last_ns: Optional[int] = None
        self._closed = False
        self.last_flush = time.monotonic()

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return sum(t.count for t in self._topics.values())

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """What has been recorded so far, by topic name."""
        return {t.name: TopicInfo(t.name, t.type_name, 'cdr', tuple(t.qos), t.type_hash, t.count)
                for t in self._topics.values()}

    def add_topic(self, name: str, type_name: str,
                  offered_qos_profiles: Iterable[dict] = (),
                  msgdef: Optional[str] = None, type_hash: Optional[str] = None) -> int:
        """Register a topic; returns its channel id.

        Parameters
        ----------
        name : str
            Topic name.
        type_name : str
            ``pkg/msg/Type``.
        offered_qos_profiles : iterable of dict
            The publishers' QoS in the rosbag2 version 9 form (see ``TopicInfo``).
        msgdef, type_hash : str, optional
            The ``ros2msg`` text and RIHS01 hash; looked up in the installed interfaces when
            not given.
        """
        if name in self._topics:
            raise ValueError(f'topic {name!r} is registered already')
        package, short = _split_type(type_name)
        full = f'{package}/msg/{short}'
        schema_id = self._schemas.get(full)
        if schema_id is None:
            text = msgdef if msgdef is not None else message_definition(full)
            schema_id = self._writer.register_schema(full, 'ros2msg', text.encode())
            self._schemas[full] = schema_id
        qos = [dict(q) for q in offered_qos_profiles]
        thash = type_hash if type_hash is not None else type_description_hash(full)
        channel_id = self._writer.register_channel(
            name, 'cdr', schema_id, {'offered_qos_profiles': qos_yaml(qos),
                                     'topic_type_hash': thash})
        self._topics[name] = _Topic(name, full, qos, thash, channel_id)
        return channel_id

    def write(self, topic: str, log_time_ns: int, data: bytes,
              publish_time_ns: Optional[int] = None) -> None:
        """Append one serialized (CDR) message of a registered topic."""
        entry = self._topics.get(topic)
        if entry is None:
            raise ValueError(f'topic {topic!r} is not registered (add_topic first)')
        if log_time_ns < 0:
            raise ValueError(f'log_time_ns must be >= 0, got {log_time_ns}')
        self._writer.add_message(entry.channel_id, log_time_ns, bytes(data),
                                 log_time_ns if publish_time_ns is None else publish_time_ns,
                                 sequence=entry.count)
        entry.count += 1
        if self._first_ns is None or log_time_ns < self._first_ns:
            self._first_ns = log_time_ns
        if self._last_ns is None or log_time_ns > self._last_ns:
            self._last_ns = log_time_ns

    def flush(self) -> None:
        """Close the open chunk and hand everything written to the OS."""
        self._writer.flush()
        self.last_flush = time.monotonic()

    def info(self) -> dict:
        """Return the rosbag2_bagfile_information mapping of what is written so far."""
        start = self._first_ns or 0
        duration = (self._last_ns - start) if self._last_ns is not None else 0
        count = self.message_count
        return {
            'version': ROSBAG2_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': [
                {'topic_metadata': {'name': t.name, 'type': t.type_name,
                                    'serialization_format': 'cdr',
                                    'offered_qos_profiles': t.qos,
                                    'type_description_hash': t.type_hash},
                 'message_count': t.count}
                for t in self._topics.values()],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.file_name],
            'files': [{'path': self.file_name,
                       'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration},
                       'message_count': count}],
            'custom_data': dict(self.custom_data) or None,
            'ros_distro': ROS_DISTRO,
        }

    def close(self) -> None:
        """Finish the MCAP file (summary, footer) and write metadata.yaml."""
        if self._closed:
            return
        self._closed = True
        info = self.info()
        text = yaml.dump({'rosbag2_bagfile_information': info}, Dumper=_RosbagDumper,
                         sort_keys=False, default_flow_style=False)
        # As rosbag2's MCAP storage: the inner mapping, for readers of a bare .mcap.
        inner = yaml.dump(info, Dumper=_RosbagDumper, sort_keys=False, default_flow_style=False)
        self._writer.add_metadata('rosbag2', {'serialized_metadata': inner,
                                              'ROS_DISTRO': ROS_DISTRO})
        self._writer.finish()
        self._stream.close()
        tmp = self.directory / (METADATA_FILE + '.tmp')
        tmp.write_text(text)
        tmp.replace(self.directory / METADATA_FILE)
