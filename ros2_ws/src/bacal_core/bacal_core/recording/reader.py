"""Read rosbag2 recordings (metadata.yaml + MCAP, profile ``ros2``, CDR messages) without ROS.

Decoding uses the ``ros2msg`` schema stored in the recording itself (mcap-ros2-support), so a
recording decodes without the ROS packages that produced it, whichever recorder wrote it
(bacal's, ``ros2 bag record``, the ``rosbags`` writer). The replay tool and ``play`` build on
this API::

    with Bag(path) as bag:                  # a rosbag2 directory or a bare .mcap file
        bag.path                            # Path given
        bag.files                           # [Path] of the .mcap files, in recording order
        bag.info                            # dict: rosbag2_bagfile_information of metadata.yaml,
                                            #   None when there is none (writer died)
        bag.topics                          # {name: metadata.TopicInfo}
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

A file whose writer died is read up to its last complete chunk (``recovery``). Errors are
``errors.BagError`` subclasses naming the path and the problem.
"""

import heapq
import logging
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, NamedTuple

from mcap.records import Message, Schema
from mcap_ros2.decoder import DecoderFactory

from bacal_core.recording.errors import (BagDecodeError, BagFormatError, BagNotFoundError,
                                         PathLike)
from bacal_core.recording.metadata import (BACAL_METADATA_RECORD, custom_data, METADATA_FILE,
                                           parse_qos_profiles, read_info, TopicInfo,
                                           topics_from_info)
from bacal_core.recording.recovery import (check_magic, file_messages, FileScan,
                                           top_level_records)
from bacal_core.recording.schema import ros_type_name

LOG = logging.getLogger(__name__)


class RawMessage(NamedTuple):
    """One recorded message, undecoded (CDR bytes as received)."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    type_name: str
    data: bytes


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
        self.info: dict | None = None
        self.warnings: list[str] = []
        self._scans: list[FileScan] | None = None
        self._light: list[FileScan] | None = None
        self._decoders: dict[tuple[str, bytes], Callable[[bytes], Any]] = {}
        if not self.path.exists():
            raise BagNotFoundError(self.path, 'no such file or directory')
        self.files = self._find_files() if self.path.is_dir() else [self.path]
        for f in self.files:
            check_magic(f)

    def _find_files(self) -> list[Path]:
        """Return the ``.mcap`` files of the directory (reading metadata.yaml into ``info``)."""
        self.info = read_info(self.path)
        if self.info is None:
            files = sorted(self.path.glob('*.mcap'))
            if not files:
                raise BagNotFoundError(self.path, 'directory holds neither metadata.yaml nor '
                                       'any .mcap file')
            return files
        names = self.info.get('relative_file_paths') or []
        if not isinstance(names, list) or not names:
            raise BagFormatError(self.path / METADATA_FILE,
                                 'relative_file_paths is empty or not a list')
        files = [self.path / str(n) for n in names]
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise BagNotFoundError(self.path, 'metadata.yaml lists missing files: '
                                   + ', '.join(missing))
        return files

    def __enter__(self) -> 'Bag':
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Release cached decoders (files are opened per pass, nothing else is held)."""
        self._decoders.clear()

    # -- metadata ---------------------------------------------------------------------------

    def _scan(self) -> list[FileScan]:
        """Scan every file once, chunks decompressed (channels, per-channel counts)."""
        if self._scans is None:
            self._scans = []
            for f in self.files:
                scan = FileScan(f)
                for _ in file_messages(scan, None, count_only=True):
                    pass
                self._scans.append(scan)
                self._add_warnings(scan)
        return self._scans

    def _top_level(self) -> list[FileScan]:
        """Scan the top-level records only (metadata, damage): no chunk is decompressed."""
        if self._scans is not None:
            return self._scans
        if self._light is None:
            self._light = []
            for f in self.files:
                scan = FileScan(f)
                for _ in top_level_records(scan):
                    pass
                self._light.append(scan)
                self._add_warnings(scan)
        return self._light

    def _add_warnings(self, scan: FileScan) -> None:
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
        return custom_data(self.path / METADATA_FILE, self.info)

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
            return topics_from_info(self.path / METADATA_FILE, self.info)
        out: dict[str, TopicInfo] = {}
        for s in self._scan():
            for cid, ch in s.channels.items():
                schema = s.schemas.get(ch.schema_id)
                qos = parse_qos_profiles(s.path, ch.topic,
                                         ch.metadata.get('offered_qos_profiles', ''))
                prev = out.get(ch.topic)
                count = s.counts.get(cid, 0) + (prev.message_count if prev else 0)
                out[ch.topic] = TopicInfo(
                    name=ch.topic, type_name=ros_type_name(schema.name if schema else ''),
                    serialization_format=ch.message_encoding, offered_qos_profiles=qos,
                    type_description_hash=ch.metadata.get('topic_type_hash', ''),
                    message_count=count)
        return out

    # -- messages ---------------------------------------------------------------------------

    def raw_messages(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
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

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, Any]]:
        """Iterate ``(topic, log_time_ns, message)`` decoded, in log-time order.

        The message objects have the field names of the ROS message (``msg.header.stamp.sec``,
        ``msg.position[0]``); sequences and fixed arrays decode as lists.

        Raises
        ------
        BagDecodeError
            When a message does not decode with its topic's schema (names topic, type, time).
        """
        for msg, schema, encoding in self._raw_with_schema(topics):
            decoder = self._decoder(msg, schema, encoding)
            try:
                decoded = decoder(msg.data)
            except Exception as exc:  # noqa: B902 - the decoder raises bare struct/index errors
                raise BagDecodeError(self.path, f'topic {msg.topic} ({msg.type_name}) message at '
                                     f'log time {msg.log_time_ns} ns does not decode: '
                                     f'{type(exc).__name__}: {exc}') from None
            yield msg.topic, msg.log_time_ns, decoded

    def _raw_with_schema(self, topics: Iterable[str] | None
                         ) -> Iterator[tuple[RawMessage, Schema | None, str]]:
        wanted = None if topics is None else set(topics)
        compressed = (self.info or {}).get('compression_mode') == 'message'
        scans = [FileScan(f) for f in self.files]
        streams = [_keyed(i, s, file_messages(s, wanted)) for i, s in enumerate(scans)]
        for _, _, _, scan, msg in heapq.merge(*streams):
            channel = scan.channels[msg.channel_id]
            schema = scan.schemas.get(channel.schema_id)
            data = bytes(msg.data)
            if compressed:
                data = _zstd_decompress(scan.path, channel.topic, data)
            raw = RawMessage(channel.topic, msg.log_time, msg.publish_time,
                             ros_type_name(schema.name if schema else ''), data)
            yield raw, schema, channel.message_encoding
        if self._scans is None:
            self._scans = scans
        for s in scans:
            self._add_warnings(s)

    def _decoder(self, msg: RawMessage, schema: Schema | None,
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


def read_messages(path: PathLike, topics: Iterable[str] | None = None
                  ) -> list[tuple[str, int, Any]]:
    """Return every decoded ``(topic, log_time_ns, message)`` of a recording, in time order."""
    with Bag(path) as bag:
        return list(bag.messages(topics))


def _keyed(index: int, scan: FileScan, messages: Iterator[Message]
           ) -> Iterator[tuple[int, int, int, FileScan, Message]]:
    """Key one file's messages for the merge: log time, then file, then order in the file."""
    for seq, msg in enumerate(messages):
        yield msg.log_time, index, seq, scan, msg


def _zstd_decompress(path: Path, topic: str, data: bytes) -> bytes:
    import zstandard
    try:
        return zstandard.ZstdDecompressor().decompress(data)
    except zstandard.ZstdError as exc:
        raise BagDecodeError(path, f'topic {topic}: message does not zstd-decompress '
                             f'({exc})') from None
