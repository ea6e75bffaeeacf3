"""rosbag2 ``metadata.yaml`` (version 9, Jazzy): read, build and write it, and its QoS form.

A topic's offered QoS profiles are dicts in the version 9 form: history, depth, reliability,
durability and liveliness as lower-case names, deadline/lifespan/liveliness_lease_duration as
``{sec, nsec}`` (``INFINITE_DURATION`` for none), avoid_ros_namespace_conventions. Older
metadata (versions 4 to 8: one YAML string, numeric policies) is read into the same form.
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import yaml

from bacal_core.recording.errors import BagFormatError, PathLike

METADATA_FILE = 'metadata.yaml'
ROSBAG2_VERSION = 9
#: The rosbag2 storage plugins whose files can be read.
STORAGE_IDENTIFIERS = ('mcap', 'sqlite3')
ROS_DISTRO = 'jazzy'
#: Name of the MCAP metadata record that repeats ``custom_data`` inside the file.
BACAL_METADATA_RECORD = 'bacal'
INFINITE_DURATION = {'sec': 9223372036, 'nsec': 854775807}

_NUMERIC_POLICIES = {
    'history': {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'},
    'reliability': {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                    4: 'best_available'},
    'durability': {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
                   4: 'best_available'},
    'liveliness': {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic', 4: 'unknown',
                   5: 'best_available'},
}


@dataclass(frozen=True)
class TopicInfo:
    """One recorded topic as rosbag2 describes it.

    ``offered_qos_profiles`` holds one dict per publisher, in the version 9 form (module
    docstring).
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


def parse_qos_profiles(path: PathLike, topic: str, value: Any) -> tuple[dict, ...]:
    """Normalise offered_qos_profiles (v9 list, or v4-v8 YAML string) to a tuple of dicts.

    Raises
    ------
    BagFormatError
        When the value is neither, naming ``path`` and ``topic``.
    """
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
    out = []
    for q in value:
        q = dict(q)
        for key, names in _NUMERIC_POLICIES.items():
            if isinstance(q.get(key), int):
                q[key] = names.get(q[key], 'unknown')
        out.append(q)
    return tuple(out)


def read_info(directory: Path) -> dict | None:
    """Return the rosbag2_bagfile_information of a directory's metadata.yaml, None if absent.

    Raises
    ------
    BagFormatError
        When the file is not YAML, has no such mapping, names another storage than MCAP or
        sqlite3 or compresses whole files.
    """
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
    if storage not in STORAGE_IDENTIFIERS:
        raise BagFormatError(meta, f'storage_identifier {storage!r} is not supported (only '
                             + ' and '.join(repr(s) for s in STORAGE_IDENTIFIERS) + ')')
    if info.get('compression_mode') == 'file':
        raise BagFormatError(meta, 'file-compressed recordings are not supported; '
                             'decompress the storage files first')
    return info


def custom_data(where: Path, info: dict | None) -> dict[str, str]:
    """Return the ``custom_data`` of a bagfile information mapping ({} when absent)."""
    data = (info or {}).get('custom_data') or {}
    if not isinstance(data, dict):
        raise BagFormatError(where, f'custom_data must be a mapping, got {data!r}')
    return {str(k): str(v) for k, v in data.items()}


def topics_from_info(where: Path, info: dict) -> dict[str, TopicInfo]:
    """Return the topics of ``topics_with_message_count``, by name; errors name ``where``."""
    entries = info['topics_with_message_count']
    if not isinstance(entries, list):
        raise BagFormatError(where, 'topics_with_message_count must be a list')
    out = {}
    for entry in entries:
        meta = entry.get('topic_metadata') if isinstance(entry, dict) else None
        if not isinstance(meta, dict) or 'name' not in meta or 'type' not in meta:
            raise BagFormatError(where, f'topic entry without name/type: {entry!r}')
        out[meta['name']] = TopicInfo(
            name=meta['name'], type_name=meta['type'],
            serialization_format=meta.get('serialization_format', 'cdr'),
            offered_qos_profiles=parse_qos_profiles(where, meta['name'],
                                                    meta.get('offered_qos_profiles')),
            type_description_hash=meta.get('type_description_hash', '') or '',
            message_count=int(entry.get('message_count', 0)))
    return out


@dataclass(frozen=True)
class FileInfo:
    """One storage file of a recording: name, message count and log-time range (ns)."""

    path: str
    message_count: int
    first_ns: int | None
    last_ns: int | None

    def entry(self) -> dict:
        """Return the file's ``files`` entry of metadata.yaml."""
        start = self.first_ns or 0
        return {'path': self.path, 'starting_time': {'nanoseconds_since_epoch': start},
                'duration': {'nanoseconds': (self.last_ns - start)
                             if self.last_ns is not None else 0},
                'message_count': self.message_count}


def bagfile_information(topics: Iterable[TopicInfo], file_name: str, first_ns: int | None,
                        last_ns: int | None, data: dict[str, str],
                        earlier: Iterable[FileInfo] = ()) -> dict:
    """Return the version 9 rosbag2_bagfile_information of a recording.

    Parameters
    ----------
    topics : iterable of TopicInfo
        The recorded topics with their message counts over every file, in registration order.
    file_name : str
        The last ``.mcap`` file's name, relative to the recording directory.
    first_ns, last_ns : int or None
        Earliest and latest log time written in ``file_name``, ns (None: no message).
    data : dict of str to str
        ``custom_data`` (empty: written as null, as rosbag2 does).
    earlier : iterable of FileInfo
        The files written before ``file_name`` (a recorder that was restarted), in order.
    """
    topics = list(topics)
    count = sum(t.message_count for t in topics)
    files = [*earlier, FileInfo(file_name, count - sum(f.message_count for f in earlier),
                                first_ns, last_ns)]
    times = [t for f in files for t in (f.first_ns, f.last_ns) if t is not None]
    start = min(times) if times else 0
    duration = (max(times) - start) if times else 0
    return {
        'version': ROSBAG2_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': count,
        'topics_with_message_count': [
            {'topic_metadata': {'name': t.name, 'type': t.type_name,
                                'serialization_format': t.serialization_format,
                                'offered_qos_profiles': list(t.offered_qos_profiles),
                                'type_description_hash': t.type_description_hash},
             'message_count': t.message_count}
            for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f.path for f in files],
        'files': [f.entry() for f in files],
        'custom_data': dict(data) or None,
        'ros_distro': ROS_DISTRO,
    }


def write_info(directory: Path, info: dict) -> None:
    """Write ``metadata.yaml`` into ``directory`` atomically (a reader never sees half of it)."""
    tmp = directory / (METADATA_FILE + '.tmp')
    tmp.write_text(to_yaml({'rosbag2_bagfile_information': info}))
    tmp.replace(directory / METADATA_FILE)


def qos_yaml(profiles: Iterable[dict]) -> str:
    """Serialise offered QoS profiles to the YAML string rosbag2 stores in MCAP channels."""
    return to_yaml(list(profiles)).rstrip('\n')


def to_yaml(value: Any) -> str:
    """Dump ``value`` as rosbag2 (yaml-cpp) does: block style, key order kept, no aliases."""
    return yaml.dump(value, Dumper=_RosbagDumper, sort_keys=False, default_flow_style=False)


class _RosbagDumper(yaml.SafeDumper):
    """Indent block sequences under their key and never alias, as yaml-cpp (rosbag2) does."""

    def ignore_aliases(self, data: Any) -> bool:
        return True

    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        super().increase_indent(flow, False)
