"""Write rosbag2 recordings as rosbag2 does: metadata.yaml version 9 + one MCAP file.

The file has profile ``ros2``, zstd chunks with CRCs, one ``ros2msg`` schema per type and the
offered QoS and type hash in each channel's metadata, so ``ros2 bag``, Foxglove and the
``rosbags`` library open it. The recorder node uses it::

    writer = BagWriter(directory, chunk_size=..., custom_data={...})
    writer.add_topic(name, type_name, offered_qos_profiles=[qos_dict, ...])
    writer.write(name, log_time_ns, cdr_bytes)
    writer.flush()                          # close the open chunk, push it to the OS
    writer.close()                          # summary, footer, metadata.yaml

Until ``close`` the directory holds no metadata.yaml, and what ``flush`` pushed out is readable
(``recovery``): a writer killed hard loses only the open chunk. A writer opened with
``resume=True`` on such an unfinished directory (the recorder restarted after it was killed)
adds the next file of the split layout, ``<name>_<k+1>.mcap``, keeps the recording's
``custom_data`` (counting the restart in ``recorder_restarts``) and on ``close`` writes a
metadata.yaml that covers every file, the earlier ones counted from what they hold.

A write the file system refuses (disk full, quota, file size limit) raises `BagWriteError`
naming the file and the space left; the writer is then ``failed``: it writes nothing more, and
what it flushed before stays readable (``recovery``). `DISK_FULL_EXIT` is the exit status of
the recorder and of ``demo``/``run`` for it.
"""

from dataclasses import dataclass
import errno
from pathlib import Path
import shutil
import time
from typing import Callable, Iterable

from mcap.writer import CompressionType, Writer

from bacal_core.recording.errors import BagError, PathLike
from bacal_core.recording.mcap_file import McapFile
from bacal_core.recording.metadata import (BACAL_METADATA_RECORD, bagfile_information, FileInfo,
                                           METADATA_FILE, qos_yaml, ROS_DISTRO, to_yaml,
                                           TopicInfo, write_info)
from bacal_core.recording.schema import message_definition, split_type, type_description_hash


#: Exit status of the recorder, ``demo`` and ``run`` when the recording's disk is full.
DISK_FULL_EXIT = 6
#: The errors of a file system that has no room for what is written.
NO_ROOM = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


class BagWriteError(BagError):
    """The file system refused a write; the message names the file and the space left."""


def free_bytes(path: Path) -> int | None:
    """Return the bytes free for ``path``'s file system, None when it cannot be asked."""
    try:
        return shutil.disk_usage(path).free
    except OSError:
        return None


def write_error(path: Path, exc: OSError) -> BagWriteError:
    """Return the `BagWriteError` of a refused write: what happened, the space left."""
    free = free_bytes(path.parent)
    room = 'free space unknown' if free is None else f'{free} bytes free'
    what = ('no room left' if exc.errno in NO_ROOM else 'write failed')
    return BagWriteError(path, f'{what} ({exc.strerror or exc}; {room} on its file system); '
                         'the recording is kept up to its last flushed chunk')


@dataclass
class _Topic:
    name: str
    type_name: str
    qos: list[dict]
    type_hash: str
    channel_id: int
    count: int = 0

    def info(self) -> TopicInfo:
        return TopicInfo(self.name, self.type_name, 'cdr', tuple(self.qos), self.type_hash,
                         self.count)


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
    resume : bool
        Continue an unfinished recording in ``directory`` (no metadata.yaml: its writer died)
        with a new file; a directory that does not exist is created as without it.

    Raises
    ------
    BagError
        When ``directory`` exists already (with ``resume``: when it holds a finished recording,
        files that are not its MCAP files, or cannot be read).
    ValueError
        When ``chunk_size`` is below 1024 bytes.
    """

    def __init__(self, directory: PathLike, chunk_size: int = 256 * 1024,
                 custom_data: dict[str, str] | None = None,
                 library: str = 'bacal-recorder', resume: bool = False) -> None:
        self.directory = Path(directory)
        if chunk_size < 1024:
            raise ValueError(f'chunk_size must be at least 1024 bytes, got {chunk_size}')
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self.earlier: list[FileInfo] = []
        self._earlier_topics: dict[str, TopicInfo] = {}
        if self.directory.exists() and not resume:
            raise BagError(self.directory, 'exists already; a recording is never overwritten')
        if self.directory.exists():
            index = self._continue()
        else:
            self.directory.mkdir(parents=True)
            index = 0
        self.file_name = f'{self.directory.name}_{index}.mcap'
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
        self._first_ns: int | None = None
        self._last_ns: int | None = None
        self._closed = False
        self.failed: BagWriteError | None = None
        self.last_flush = time.monotonic()

    def _continue(self) -> int:
        """Take in the files of an unfinished recording; return the index of the next file."""
        if (self.directory / METADATA_FILE).exists():
            raise BagError(self.directory, f'holds a finished recording ({METADATA_FILE}); '
                           'it is never continued')
        prefix = f'{self.directory.name}_'
        names = sorted(self.directory.iterdir(), key=lambda p: p.name)
        indices: dict[int, Path] = {}
        for path in names:
            number = path.name[len(prefix):-len('.mcap')]
            if not (path.name.startswith(prefix) and path.suffix == '.mcap'
                    and number.isdigit()):
                raise BagError(path, f'is not a file of the recording ({prefix}<k>.mcap); '
                               'the recording is not continued')
            indices[int(number)] = path
        recorded: dict[str, str] = {}
        for index in sorted(indices):
            storage = McapFile(indices[index])
            span = storage.time_range()
            topics = storage.topics()
            self.earlier.append(FileInfo(indices[index].name,
                                         sum(t.message_count for t in topics.values()),
                                         None if span is None else span.start_ns,
                                         None if span is None else span.end_ns))
            for name, t in topics.items():
                known = self._earlier_topics.get(name)
                count = t.message_count + (known.message_count if known else 0)
                self._earlier_topics[name] = TopicInfo(
                    name, t.type_name, t.serialization_format,
                    (known or t).offered_qos_profiles, t.type_description_hash, count)
            if not recorded:
                recorded = storage.embedded_metadata().get(BACAL_METADATA_RECORD, {})
        restarts = int(recorded.get('recorder_restarts', '0') or 0) + 1
        self.custom_data = {**self.custom_data, **recorded,
                            'recorder_restarts': str(restarts)}
        return max(indices) + 1 if indices else 0

    @property
    def message_count(self) -> int:
        """Messages written so far into this writer's file."""
        return sum(t.count for t in self._topics.values())

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """What has been recorded so far, by topic name (earlier files of a resumed one too)."""
        out = dict(self._earlier_topics)
        for t in self._topics.values():
            known = out.get(t.name)
            mine = t.info()
            out[t.name] = mine if known is None else TopicInfo(
                t.name, t.type_name, 'cdr', mine.offered_qos_profiles, t.type_hash,
                known.message_count + t.count)
        return out

    def add_topic(self, name: str, type_name: str,
                  offered_qos_profiles: Iterable[dict] = (),
                  msgdef: str | None = None, type_hash: str | None = None) -> int:
        """Register a topic; returns its channel id.

        Parameters
        ----------
        name : str
            Topic name.
        type_name : str
            ``pkg/msg/Type``.
        offered_qos_profiles : iterable of dict
            The publishers' QoS in the rosbag2 version 9 form (``metadata``).
        msgdef, type_hash : str, optional
            The ``ros2msg`` text and RIHS01 hash; looked up in the installed interfaces
            (``schema``) when not given.

        Raises
        ------
        ValueError
            When the topic is registered already or the type's interface files are not found.
        """
        if name in self._topics:
            raise ValueError(f'topic {name!r} is registered already')
        package, short = split_type(type_name)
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
              publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message of a registered topic (times in ns)."""
        entry = self._topics.get(topic)
        if entry is None:
            raise ValueError(f'topic {topic!r} is not registered (add_topic first)')
        if log_time_ns < 0:
            raise ValueError(f'log_time_ns must be >= 0, got {log_time_ns}')
        self._guard(lambda: self._writer.add_message(
            entry.channel_id, log_time_ns, bytes(data),
            log_time_ns if publish_time_ns is None else publish_time_ns, sequence=entry.count))
        entry.count += 1
        if self._first_ns is None or log_time_ns < self._first_ns:
            self._first_ns = log_time_ns
        if self._last_ns is None or log_time_ns > self._last_ns:
            self._last_ns = log_time_ns

    def flush(self) -> None:
        """Close the open chunk and hand everything written to the OS."""
        self._guard(self._writer.flush)
        self.last_flush = time.monotonic()

    def _guard(self, operation: Callable[[], object]) -> None:
        """Run a write; a refused one marks the writer failed and raises `BagWriteError`."""
        if self.failed is not None:
            raise self.failed
        try:
            operation()
            self._stream.flush()
        except OSError as exc:
            self.failed = write_error(self.directory / self.file_name, exc)
            raise self.failed from None

    def info(self) -> dict:
        """Return the rosbag2_bagfile_information mapping of what is written so far."""
        return bagfile_information(self.topics.values(), self.file_name, self._first_ns,
                                   self._last_ns, self.custom_data, self.earlier)

    def close(self) -> None:
        """Finish the MCAP file (summary, footer) and write metadata.yaml."""
        if self._closed:
            return
        self._closed = True
        if self.failed is not None:
            try:  # nothing more fits; the reader recovers the flushed chunks
                self._stream.close()
            except OSError:
                pass
            return
        info = self.info()
        # As rosbag2's MCAP storage: the inner mapping, for readers of a bare .mcap.
        self._writer.add_metadata('rosbag2', {'serialized_metadata': to_yaml(info),
                                              'ROS_DISTRO': ROS_DISTRO})
        self._writer.finish()
        self._stream.close()
        write_info(self.directory, info)
