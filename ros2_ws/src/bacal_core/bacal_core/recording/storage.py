"""What one storage file of a recording offers the reader, whichever its format (MCAP, sqlite3).

A rosbag2 recording is a directory of storage files (several when split) of one format, named by
``storage_identifier``. Each file is opened as a ``StorageFile``: its topics with the message
counts its data gives, its time range, its messages in log-time order with the schema to decode
them, the metadata it embeds and what was lost reading it.
"""

from dataclasses import dataclass
from pathlib import Path
import re
from typing import Iterator, NamedTuple, Protocol

from mcap.records import Schema

from bacal_core.recording.metadata import TopicInfo

#: File name suffix of each storage identifier rosbag2 writes.
SUFFIXES = {'mcap': '.mcap', 'sqlite3': '.db3'}
#: Topic name and type name endings of a service's introspection events (rosbag2's test).
SERVICE_EVENT_TOPIC = '/_service_event'
SERVICE_EVENT_TYPE = '_Event'


class RawMessage(NamedTuple):
    """One recorded message, undecoded (CDR bytes as received)."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    type_name: str
    data: bytes


class StoredMessage(NamedTuple):
    """A message as a storage file holds it, with what decodes it.

    ``schema`` is None when the file holds no definition for the type; ``no_schema`` then says
    why (and where a definition was looked for).
    """

    raw: RawMessage
    encoding: str
    schema: Schema | None
    no_schema: str = ''


@dataclass(frozen=True)
class TimeRange:
    """Earliest and latest log time of the messages, ns since the epoch."""

    start_ns: int
    end_ns: int


class StorageFile(Protocol):
    """One storage file of a recording, opened for reading (module docstring)."""

    path: Path
    storage_identifier: str
    warnings: list[str]

    @property
    def lost_bytes(self) -> int:
        """Bytes of incomplete records skipped at the end of the file."""

    def topics(self) -> dict[str, TopicInfo]:
        """Return the topics of the file by name, ``message_count`` counted from its data."""

    def time_range(self) -> TimeRange | None:
        """Return the log-time range of the file's messages (None: it holds none)."""

    def messages(self, wanted: set[str] | None) -> Iterator[StoredMessage]:
        """Yield the messages of the ``wanted`` topics (all when None) in log-time order."""

    def embedded_metadata(self) -> dict[str, dict[str, str]]:
        """Return the metadata records the file embeds, by name (MCAP metadata form)."""


def is_service_event(topic: str, type_name: str) -> bool:
    """Tell whether a topic carries a service's introspection events (``pkg/srv/X_Event``)."""
    return (topic.endswith(SERVICE_EVENT_TOPIC) and len(topic) > len(SERVICE_EVENT_TOPIC)
            and '/srv/' in type_name and type_name.endswith(SERVICE_EVENT_TYPE))


def storage_of(path: Path) -> str:
    """Return the storage identifier of a file by its suffix (MCAP unless ``.db3``)."""
    return 'sqlite3' if path.suffix == SUFFIXES['sqlite3'] else 'mcap'


def find_storage_files(directory: Path) -> list[Path]:
    """Return the storage files of a directory without metadata.yaml, in recording order.

    Split recordings name their files ``<name>_<k>``: they sort by the numbers in the name, so
    ``_10`` follows ``_9``.
    """
    files = [p for suffix in SUFFIXES.values() for p in directory.glob(f'*{suffix}')
             if p.is_file()]
    return sorted(files, key=_natural_key)


def _natural_key(path: Path) -> list:
    return [(0, int(part), '') if part.isdigit() else (1, 0, part)
            for part in re.split(r'(\d+)', path.name)]
