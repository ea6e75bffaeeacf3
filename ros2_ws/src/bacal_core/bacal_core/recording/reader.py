"""Read rosbag2 recordings (metadata.yaml + MCAP or sqlite3 storage, CDR messages) without ROS.

Decoding uses the message definition stored in the recording itself (MCAP ``ros2msg`` schemas,
sqlite3 ``message_definitions``; else the installed one, ``sqlite3_file``) with the ``rosbags``
CDR deserializer (its numeric arrays turned into lists, ``uint8``/``byte`` arrays into bytes, as
``messages`` promises), so a recording decodes without the ROS packages that produced it,
whichever recorder wrote it (bacal's, ``ros2 bag record``, the ``rosbags`` writer). Only the
topics asked for are decoded. The replay, play and info tools build on this API::

    with Bag(path) as bag:                  # a rosbag2 directory, or a bare .mcap or .db3 file
        bag.path                            # Path given
        bag.files                           # [Path] of the storage files, in recording order
        bag.storage_identifier              # 'mcap' or 'sqlite3'
        bag.info                            # dict: rosbag2_bagfile_information of metadata.yaml,
                                            #   None when there is none (writer died)
        bag.topics                          # {name: metadata.TopicInfo}, message_count counted
                                            #   from the data (zero-count topics included)
        bag.time_range                      # storage.TimeRange of the log times, None if empty
        bag.ros_distro                      # str, '' when nothing says
        bag.metadata                        # {key: str}: metadata.yaml custom_data merged with
                                            #   the MCAP metadata record 'bacal'; the recorder
                                            #   stores software_version, recorder, started_utc,
                                            #   stand_parameters (the YAML text),
                                            #   stand_params_file and scenario (when given)
        bag.mcap_metadata                   # {record name: {key: str}} embedded in the files
        for topic, log_time_ns, msg in bag.messages(topics=None):
            ...                             # decoded messages in log-time order
        for raw in bag.raw_messages(topics=None):
            raw.topic, raw.log_time_ns, raw.publish_time_ns, raw.type_name, raw.data  # CDR bytes
        bag.warnings                        # [str]: what was lost (truncated tail, bad CRC, a
                                            #   topic skipped for its schema)
        bag.lost_bytes                      # bytes of incomplete records skipped at file ends

    read_messages(path, topics=None)        # shorthand: list of (topic, log_time_ns, msg)

A file whose writer died is read up to its last complete chunk (``recovery``). A topic whose
schema is missing or does not parse is skipped by ``messages`` with one warning naming it and
why; the other topics decode. Errors are ``errors.BagError`` subclasses naming the path and the
problem.
"""

import heapq
import logging
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

from mcap.records import Schema

from bacal_core.recording.errors import (BagDecodeError, BagFormatError, BagNotFoundError,
                                         PathLike)
from bacal_core.recording.mcap_file import McapFile
from bacal_core.recording.metadata import (BACAL_METADATA_RECORD, custom_data, METADATA_FILE,
                                           read_info, TopicInfo, topics_from_info)
from bacal_core.recording.schema import ros_type_name
from bacal_core.recording.sqlite3_file import Sqlite3File
from bacal_core.recording.storage import (find_storage_files, RawMessage, storage_of,
                                          StorageFile, StoredMessage, SUFFIXES, TimeRange)

LOG = logging.getLogger(__name__)


def open_storage(path: Path, storage_identifier: str) -> StorageFile:
    """Open one storage file of the given storage ('mcap' or 'sqlite3').

    Raises
    ------
    BagFormatError
        When the storage is another, or the file is not of it.
    BagNotFoundError
        When the file cannot be read.
    """
    if storage_identifier == 'mcap':
        return McapFile(path)
    if storage_identifier == 'sqlite3':
        return Sqlite3File(path)
    raise BagFormatError(path, f'storage_identifier {storage_identifier!r} is not supported '
                         "(only 'mcap' and 'sqlite3')")


class Bag:
    """A rosbag2 recording (directory) or a bare storage file, opened for reading.

    Parameters
    ----------
    path : str or os.PathLike
        A rosbag2 directory (``metadata.yaml`` + storage files, several when split; without
        ``metadata.yaml`` every ``.mcap`` and ``.db3`` in it is read, in name order) or a
        single ``.mcap`` or ``.db3`` file.

    Raises
    ------
    BagNotFoundError
        When ``path`` does not exist or a directory holds no storage file.
    BagFormatError
        When a file is not of its storage or metadata.yaml is unreadable or names another
        storage.
    """

    def __init__(self, path: PathLike) -> None:
        self.path = Path(path)
        self.info: dict | None = None
        self.warnings: list[str] = []
        self._decoders: dict[tuple[str, bytes], Callable[[bytes], Any]] = {}
        self._skipped: set[str] = set()
        if not self.path.exists():
            raise BagNotFoundError(self.path, 'no such file or directory')
        self.files = self._find_files() if self.path.is_dir() else [self.path]
        stated = self.info.get('storage_identifier') if self.info is not None else None
        self._storage = [open_storage(f, str(stated) if stated else storage_of(f))
                         for f in self.files]

    def _find_files(self) -> list[Path]:
        """Return the storage files of the directory (reading metadata.yaml into ``info``)."""
        self.info = read_info(self.path)
        if self.info is None:
            files = find_storage_files(self.path)
            if not files:
                raise BagNotFoundError(self.path, 'directory holds neither metadata.yaml nor '
                                       'any ' + ' or '.join(SUFFIXES.values()) + ' file')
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

    def _warn(self, warnings: Iterable[str]) -> None:
        for w in warnings:
            if w not in self.warnings:
                self.warnings.append(w)
                LOG.warning(w)

    def _collect(self) -> None:
        for s in self._storage:
            self._warn(s.warnings)

    @property
    def storage_identifier(self) -> str:
        """The storage of the files: 'mcap' or 'sqlite3'."""
        stated = (self.info or {}).get('storage_identifier')
        return str(stated) if stated else self._storage[0].storage_identifier

    @property
    def lost_bytes(self) -> int:
        """Bytes of incomplete records skipped at the ends of the files."""
        lost = sum(s.lost_bytes for s in self._storage)
        self._collect()
        return lost

    @property
    def mcap_metadata(self) -> dict[str, dict[str, str]]:
        """Every metadata record embedded in the files, by name (later files override)."""
        out: dict[str, dict[str, str]] = {}
        for s in self._storage:
            for name, values in s.embedded_metadata().items():
                out.setdefault(name, {}).update(values)
        self._collect()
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
    def ros_distro(self) -> str:
        """The ROS distribution that wrote the recording ('' when nothing says)."""
        stated = (self.info or {}).get('ros_distro')
        if stated:
            return str(stated)
        return self.mcap_metadata.get('rosbag2', {}).get('ROS_DISTRO', '')

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Recorded topics by name, counts from the data (metadata.yaml topics included)."""
        out: dict[str, TopicInfo] = {}
        if self.info is not None and self.info.get('topics_with_message_count') is not None:
            for name, t in topics_from_info(self.path / METADATA_FILE, self.info).items():
                out[name] = TopicInfo(t.name, t.type_name, t.serialization_format,
                                      t.offered_qos_profiles, t.type_description_hash, 0)
        counts: dict[str, int] = {}
        for s in self._storage:
            for name, t in s.topics().items():
                counts[name] = counts.get(name, 0) + t.message_count
                if name not in out:
                    out[name] = t
        self._collect()
        return {name: TopicInfo(t.name, t.type_name, t.serialization_format,
                                t.offered_qos_profiles, t.type_description_hash,
                                counts.get(name, 0))
                for name, t in out.items()}

    @property
    def time_range(self) -> TimeRange | None:
        """Earliest and latest log time over the files (None: no message)."""
        ranges = [r for r in (s.time_range() for s in self._storage) if r is not None]
        self._collect()
        if not ranges:
            return None
        return TimeRange(min(r.start_ns for r in ranges), max(r.end_ns for r in ranges))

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
        for stored in self._stored(topics):
            yield stored.raw

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, Any]]:
        """Iterate ``(topic, log_time_ns, message)`` decoded, in log-time order.

        The message objects have the field names of the ROS message (``msg.header.stamp.sec``,
        ``msg.position[0]``); sequences and fixed arrays decode as lists. A topic without a
        usable schema is skipped with one warning (``warnings``).

        Raises
        ------
        BagDecodeError
            When a message does not decode with its topic's schema (names topic, type, time).
        """
        for stored in self._stored(topics):
            msg = stored.raw
            if msg.topic in self._skipped:
                continue
            decoder = self._decoder(stored)
            if decoder is None:
                continue
            try:
                decoded = decoder(msg.data)
            except Exception as exc:  # noqa: B902 - the decoder raises bare struct/index errors
                raise BagDecodeError(self.path, f'topic {msg.topic} ({msg.type_name}) message at '
                                     f'log time {msg.log_time_ns} ns does not decode: '
                                     f'{type(exc).__name__}: {exc}') from None
            yield msg.topic, msg.log_time_ns, decoded

    def _stored(self, topics: Iterable[str] | None) -> Iterator[StoredMessage]:
        wanted = None if topics is None else set(topics)
        compressed = (self.info or {}).get('compression_mode') == 'message'
        streams = [_keyed(i, s.messages(wanted)) for i, s in enumerate(self._storage)]
        for _, _, _, stored in heapq.merge(*streams):
            if compressed:
                raw = stored.raw._replace(data=_zstd_decompress(self.path, stored.raw.topic,
                                                                stored.raw.data))
                stored = stored._replace(raw=raw)
            yield stored
        self._collect()

    def _decoder(self, stored: StoredMessage) -> Callable[[bytes], Any] | None:
        """Return the decoder of a message's topic; None (topic skipped, warned) without one."""
        msg, schema = stored.raw, stored.schema
        problem = ''
        if stored.encoding != 'cdr':
            problem = f"message encoding {stored.encoding!r} is not 'cdr'"
        elif schema is None:
            problem = f'no schema: {stored.no_schema}'
        elif schema.encoding != 'ros2msg':
            problem = f"schema encoding {schema.encoding!r}; only 'ros2msg' schemas decode"
        if problem:
            self._skip(msg, problem)
            return None
        assert schema is not None
        key = (schema.name, bytes(schema.data))
        decoder = self._decoders.get(key)
        if decoder is None:
            try:
                decoder = _parse(schema)
            except Exception as exc:  # noqa: B902 - the schema parser raises assorted errors
                self._skip(msg, f'schema {schema.name} does not parse: '
                           f'{type(exc).__name__}: {exc}')
                return None
            self._decoders[key] = decoder
        return decoder

    def _skip(self, msg: RawMessage, problem: str) -> None:
        """Skip a topic from now on, with one warning naming it and why."""
        self._skipped.add(msg.topic)
        self._warn([f'{self.path}: topic {msg.topic} ({msg.type_name or "no type"}) skipped: '
                    f'{problem}'])


def _parse(schema: Schema) -> Callable[[bytes], Any]:
    """Return the CDR decoder of a ``ros2msg`` schema (rosbags, a type store of its own).

    Bytes after the message are ignored, as by the ROS deserializer: rclpy pads the end of a
    message to eight bytes, which rosbags' own size check refuses.
    """
    from rosbags.typesys import get_typestore, get_types_from_msg, Stores
    name = ros_type_name(schema.name)
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(bytes(schema.data).decode(), name))
    msgdef = store.get_msgdef(name)
    cls, little, big = msgdef.cls, msgdef.deserialize_cdr_le, msgdef.deserialize_cdr_be
    plain = _plain_converter(name, store.fielddefs, {})

    def decode(data: bytes) -> Any:
        head = data[:2]
        if head == b'\x00\x01':
            msg = little(data[4:], 0, cls, store)[0]
        elif head == b'\x00\x00':
            msg = big(data[4:], 0, cls, store)[0]
        else:
            raise ValueError(f'CDR encapsulation {bytes(data[:4])!r} is not plain CDR')
        return msg if plain is None else plain(msg)
    return decode


#: Element types whose arrays decode as ``bytes``; every other numeric array becomes a list.
_BYTE_TYPES = ('uint8', 'byte', 'octet')


def _plain_converter(name: str, fielddefs: dict[str, Any],
                     cache: dict[str, Callable[[Any], Any] | None]
                     ) -> Callable[[Any], Any] | None:
    """Return what turns the numpy arrays of a decoded ``name`` into lists (None: it has none).

    rosbags decodes numeric arrays as numpy arrays; the reader's messages carry lists (bytes
    for ``uint8``), so a field compares and prints the same whatever decoded it.
    """
    from rosbags.typesys.base import Nodetype
    if name in cache:
        return cache[name]
    cache[name] = None
    steps: list[tuple[str, str, Callable[[Any], Any] | None]] = []
    for field, (kind, detail) in fielddefs[name][1]:
        if kind == Nodetype.NAME:
            sub = _plain_converter(detail, fielddefs, cache)
            if sub is not None:
                steps.append((field, 'one', sub))
        elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            (element_kind, element), _ = detail
            if element_kind == Nodetype.BASE and element[0] not in ('string', 'wstring'):
                steps.append((field, 'bytes' if element[0] in _BYTE_TYPES else 'list', None))
            elif element_kind == Nodetype.NAME:
                sub = _plain_converter(element, fielddefs, cache)
                if sub is not None:
                    steps.append((field, 'each', sub))
    if not steps:
        return None

    def convert(msg: Any) -> Any:
        for field, how, sub in steps:
            value = getattr(msg, field)
            if how == 'list':
                setattr(msg, field, value.tolist())
            elif how == 'bytes':
                setattr(msg, field, value.tobytes())
            elif how == 'one':
                sub(value)  # type: ignore[misc]
            else:
                for item in value:
                    sub(item)  # type: ignore[misc]
        return msg
    cache[name] = convert
    return convert


def read_messages(path: PathLike, topics: Iterable[str] | None = None
                  ) -> list[tuple[str, int, Any]]:
    """Return every decoded ``(topic, log_time_ns, message)`` of a recording, in time order."""
    with Bag(path) as bag:
        return list(bag.messages(topics))


def _keyed(index: int, messages: Iterator[StoredMessage]
           ) -> Iterator[tuple[int, int, int, StoredMessage]]:
    """Key one file's messages for the merge: log time, then file, then order in the file."""
    for seq, stored in enumerate(messages):
        yield stored.raw.log_time_ns, index, seq, stored


def _zstd_decompress(path: Path, topic: str, data: bytes) -> bytes:
    import zstandard
    try:
        return zstandard.ZstdDecompressor().decompress(data)
    except zstandard.ZstdError as exc:
        raise BagDecodeError(path, f'topic {topic}: message does not zstd-decompress '
                             f'({exc})') from None
