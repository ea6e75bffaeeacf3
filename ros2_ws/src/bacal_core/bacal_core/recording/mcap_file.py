"""One MCAP storage file (profile ``ros2``) opened for reading: a ``storage.StorageFile``.

Message counts and the time range come from the summary's statistics record when the file has
a whole summary (a writer that finished wrote it from what it wrote); a file without one (its
writer died) or without statistics is scanned chunk by chunk instead (``recovery``).
"""

from pathlib import Path
from typing import Iterator

from mcap.reader import make_reader
from mcap.records import Channel, Schema
from mcap.summary import Summary

from bacal_core.recording.metadata import parse_qos_profiles, TopicInfo
from bacal_core.recording.recovery import (check_magic, file_messages, FileScan,
                                           top_level_records)
from bacal_core.recording.schema import ros_type_name
from bacal_core.recording.storage import RawMessage, StoredMessage, TimeRange


class McapFile:
    """An MCAP file of a recording.

    Raises
    ------
    BagNotFoundError
        When the file cannot be read.
    BagFormatError
        When it does not start with the MCAP magic.
    """

    storage_identifier = 'mcap'

    def __init__(self, path: Path) -> None:
        check_magic(path)
        self.path = path
        self.warnings: list[str] = []
        self._light: FileScan | None = None
        self._full: FileScan | None = None
        self._summary: Summary | None = None
        self._summary_read = False

    @property
    def lost_bytes(self) -> int:
        """Bytes of incomplete records skipped at the end of the file."""
        return self._top_level().lost_bytes

    def _top_level(self) -> FileScan:
        """Scan the top-level records only (metadata, damage): no chunk is decompressed."""
        if self._full is not None:
            return self._full
        if self._light is None:
            self._light = FileScan(self.path)
            for _ in top_level_records(self._light):
                pass
            self._note(self._light)
        return self._light

    def _counted(self) -> FileScan:
        """Scan every chunk once, decompressed, counting messages per channel."""
        if self._full is None:
            scan = FileScan(self.path)
            for _ in file_messages(scan, None, count_only=True):
                pass
            self._note(scan)
            self._full = scan
        return self._full

    def _statistics(self) -> Summary | None:
        """Return the summary when it is whole and has a statistics record, else None."""
        if not self._summary_read:
            self._summary_read = True
            try:
                with open(self.path, 'rb') as f:
                    summary = make_reader(f).get_summary()
            except Exception:  # noqa: B902 - any damage just means no usable summary
                summary = None
            if summary is not None and summary.statistics is not None:
                self._summary = summary
        return self._summary

    def _note(self, scan: FileScan) -> None:
        self.warnings += [w for w in scan.warnings if w not in self.warnings]

    def topics(self) -> dict[str, TopicInfo]:
        """Return the file's topics by name, counts from the statistics or a scan."""
        summary = self._statistics()
        if summary is not None:
            assert summary.statistics is not None
            channels, schemas = summary.channels, summary.schemas
            counts = summary.statistics.channel_message_counts
        else:
            scan = self._counted()
            channels, schemas, counts = scan.channels, scan.schemas, scan.counts
        out: dict[str, TopicInfo] = {}
        for cid, ch in sorted(channels.items()):
            prev = out.get(ch.topic)
            count = counts.get(cid, 0) + (prev.message_count if prev else 0)
            out[ch.topic] = _topic_info(self.path, ch, schemas.get(ch.schema_id), count)
        return out

    def time_range(self) -> TimeRange | None:
        """Return the log-time range of the file's messages (None: it holds none)."""
        summary = self._statistics()
        if summary is not None:
            stats = summary.statistics
            assert stats is not None
            if stats.message_count == 0:
                return None
            return TimeRange(stats.message_start_time, stats.message_end_time)
        scan = self._counted()
        if scan.first_ns is None or scan.last_ns is None:
            return None
        return TimeRange(scan.first_ns, scan.last_ns)

    def messages(self, wanted: set[str] | None) -> Iterator[StoredMessage]:
        """Yield the messages of the ``wanted`` topics (all when None) in log-time order."""
        scan = FileScan(self.path)
        for msg in file_messages(scan, wanted):
            channel = scan.channels[msg.channel_id]
            schema = scan.schemas.get(channel.schema_id)
            raw = RawMessage(channel.topic, msg.log_time, msg.publish_time,
                             ros_type_name(schema.name if schema else ''), bytes(msg.data))
            yield StoredMessage(raw, channel.message_encoding, schema,
                                '' if schema else 'its MCAP channel has no schema')
        self._note(scan)
        if self._full is None:
            self._full = scan

    def embedded_metadata(self) -> dict[str, dict[str, str]]:
        """Return the file's MCAP metadata records by name."""
        return self._top_level().metadata


def _topic_info(path: Path, channel: Channel, schema: Schema | None, count: int) -> TopicInfo:
    qos = parse_qos_profiles(path, channel.topic,
                             channel.metadata.get('offered_qos_profiles', ''))
    return TopicInfo(name=channel.topic, type_name=ros_type_name(schema.name if schema else ''),
                     serialization_format=channel.message_encoding, offered_qos_profiles=qos,
                     type_description_hash=channel.metadata.get('topic_type_hash', ''),
                     message_count=count)
