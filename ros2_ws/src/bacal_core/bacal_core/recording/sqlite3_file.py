"""One sqlite3 storage file (``.db3``) of rosbag2 opened for reading: a ``storage.StorageFile``.

Read with the standard library's ``sqlite3``, read-only. The tables rosbag2 writes: ``topics``
(id, name, type, serialization_format, offered_qos_profiles as a YAML string, and since Iron
type_description_hash), ``messages`` (topic_id, timestamp in ns, CDR data), since Iron
``message_definitions`` (topic_type, encoding ``ros2msg``/``ros2idl``, the definition text) and
``metadata`` (the bag's metadata as YAML), ``schema`` (schema_version, ros_distro).

A type the file holds no definition for decodes with the definition installed under
``AMENT_PREFIX_PATH`` (``schema.message_definition``), when there is one.
"""

from pathlib import Path
import sqlite3
from typing import Iterator

from mcap.records import Schema

from bacal_core.recording.errors import BagFormatError, BagNotFoundError
from bacal_core.recording.metadata import parse_qos_profiles, TopicInfo
from bacal_core.recording.schema import message_definition
from bacal_core.recording.storage import RawMessage, StoredMessage, TimeRange

SQLITE_MAGIC = b'SQLite format 3\x00'


class Sqlite3File:
    """A ``.db3`` file of a recording.

    Raises
    ------
    BagNotFoundError
        When the file cannot be read.
    BagFormatError
        When it is not an sqlite3 database or lacks the ``topics`` and ``messages`` tables.
    """

    storage_identifier = 'sqlite3'
    lost_bytes = 0

    def __init__(self, path: Path) -> None:
        self.path = path
        self.warnings: list[str] = []
        try:
            with open(path, 'rb') as f:
                head = f.read(len(SQLITE_MAGIC))
        except OSError as exc:
            raise BagNotFoundError(path, f'cannot read ({exc.strerror})') from None
        if head != SQLITE_MAGIC:
            raise BagFormatError(path, f'not an sqlite3 database (starts with {head!r})')
        self._tables = {row[0] for row in self._query(
            "SELECT name FROM sqlite_master WHERE type = 'table'")}
        missing = {'topics', 'messages'} - self._tables
        if missing:
            raise BagFormatError(path, 'not a rosbag2 sqlite3 file: no table '
                                 + ', '.join(sorted(missing)))
        self._rows = self._topic_rows()
        self._schemas: dict[str, tuple[Schema | None, str]] = {}

    def _connect(self) -> sqlite3.Connection:
        """Open read-only; a database whose -shm file cannot be made is read as immutable."""
        try:
            conn = sqlite3.connect(f'file:{self.path}?mode=ro', uri=True)
            conn.execute('SELECT 1 FROM sqlite_master LIMIT 1').fetchall()
            return conn
        except sqlite3.Error:
            return sqlite3.connect(f'file:{self.path}?immutable=1', uri=True)

    def _query(self, sql: str, args: tuple = ()) -> list[tuple]:
        try:
            conn = self._connect()
            try:
                return conn.execute(sql, args).fetchall()
            finally:
                conn.close()
        except sqlite3.Error as exc:
            raise BagFormatError(self.path, f'sqlite3 error: {exc}') from None

    def _topic_rows(self) -> dict[int, TopicInfo]:
        columns = {row[1] for row in self._query('PRAGMA table_info(topics)')}
        hash_column = 'type_description_hash' if 'type_description_hash' in columns else "''"
        rows = self._query(f'SELECT id, name, type, serialization_format, offered_qos_profiles, '
                           f'{hash_column} FROM topics ORDER BY id')
        return {tid: TopicInfo(name=name, type_name=type_name, serialization_format=fmt,
                               offered_qos_profiles=parse_qos_profiles(self.path, name, qos),
                               type_description_hash=thash or '')
                for tid, name, type_name, fmt, qos, thash in rows}

    def topics(self) -> dict[str, TopicInfo]:
        """Return the file's topics by name, counts from ``COUNT`` over ``messages``."""
        counts = dict(self._query('SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id'))
        out: dict[str, TopicInfo] = {}
        for tid, info in self._rows.items():
            prev = out.get(info.name)
            count = counts.get(tid, 0) + (prev.message_count if prev else 0)
            out[info.name] = TopicInfo(info.name, info.type_name, info.serialization_format,
                                       info.offered_qos_profiles, info.type_description_hash,
                                       count)
        return out

    def time_range(self) -> TimeRange | None:
        """Return the log-time range of the file's messages (None: it holds none)."""
        ((first, last),) = self._query('SELECT MIN(timestamp), MAX(timestamp) FROM messages')
        return None if first is None else TimeRange(int(first), int(last))

    def messages(self, wanted: set[str] | None) -> Iterator[StoredMessage]:
        """Yield the messages of the ``wanted`` topics (all when None) in timestamp order."""
        ids = [tid for tid, info in self._rows.items() if wanted is None or info.name in wanted]
        if not ids:
            return
        marks = ', '.join('?' * len(ids))
        try:
            conn = self._connect()
            try:
                cursor = conn.execute(f'SELECT topic_id, timestamp, data FROM messages WHERE '
                                      f'topic_id IN ({marks}) ORDER BY timestamp, id', ids)
                for tid, stamp, data in cursor:
                    info = self._rows[tid]
                    schema, why = self._schema(info.type_name)
                    raw = RawMessage(info.name, int(stamp), int(stamp), info.type_name,
                                     bytes(data))
                    yield StoredMessage(raw, info.serialization_format, schema, why)
            finally:
                conn.close()
        except sqlite3.Error as exc:
            raise BagFormatError(self.path, f'sqlite3 error: {exc}') from None

    def _schema(self, type_name: str) -> tuple[Schema | None, str]:
        """Return the definition of a type (stored, else installed) or why there is none."""
        found = self._schemas.get(type_name)
        if found is None:
            stored = []
            if 'message_definitions' in self._tables:
                stored = self._query('SELECT encoding, encoded_message_definition FROM '
                                     'message_definitions WHERE topic_type = ?', (type_name,))
            stored = [(enc, text) for enc, text in stored if text]
            if stored:
                encoding, text = stored[0]
                found = (_schema(type_name, encoding, text), '')
            else:
                try:
                    found = (_schema(type_name, 'ros2msg', message_definition(type_name)), '')
                except ValueError as exc:
                    found = (None, f'the file stores no definition of it and none is installed '
                                   f'({exc})')
            self._schemas[type_name] = found
        return found

    def embedded_metadata(self) -> dict[str, dict[str, str]]:
        """Return the bag metadata and ROS distribution stored in the file, MCAP style."""
        out: dict[str, str] = {}
        if 'metadata' in self._tables:
            rows = self._query('SELECT metadata FROM metadata ORDER BY id DESC LIMIT 1')
            if rows:
                out['serialized_metadata'] = str(rows[0][0])
        if 'schema' in self._tables:
            rows = self._query('SELECT ros_distro FROM schema ORDER BY schema_version DESC '
                               'LIMIT 1')
            if rows and rows[0][0]:
                out['ROS_DISTRO'] = str(rows[0][0])
        return {'rosbag2': out} if out else {}


def _schema(type_name: str, encoding: str, text: str) -> Schema:
    return Schema(id=0, name=type_name, encoding=encoding, data=text.encode())
