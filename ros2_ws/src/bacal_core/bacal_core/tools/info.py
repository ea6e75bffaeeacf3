"""Describe a recording as ``ros2 bag info`` does: ``./bacal info BAG [--json]``.

BAG is any rosbag2 recording: a directory with metadata.yaml and one or several (split) MCAP
or sqlite3 files, a directory of such files without metadata.yaml, or a bare ``.mcap`` or
``.db3`` file. Every topic is listed with its type and message count (zero-count topics too);
the counts and times come from the data (``recording.reader``), not from metadata.yaml. As in
``ros2 bag info``, the events of introspected services (topics ``<service>/_service_event`` of
type ``pkg/srv/X_Event``) are listed as services and left out of ``Messages``.

``--json`` prints one JSON object instead: ``path``, ``storage``, ``ros_distro``, ``files``
(relative to the recording directory), ``size_bytes``, ``start_ns`` and ``end_ns`` (null
without messages), ``duration_s``, ``messages`` (every message, service events included),
``topics`` (``{topic: {"type": ..., "count": N}}``, service-event topics included),
``services`` (``{service: {"type": "pkg/srv/X", "count": N}}``), ``serialization_formats``
(``{topic: "cdr"}``) and ``warnings`` (what the reader could not read, also logged on stderr).

An unreadable recording prints one line on stderr and exits with status 3; bad arguments exit 2.

Pure module: no rclpy.
"""

import argparse
import json
from pathlib import Path
import sys
import time
from typing import Any

from bacal_core.recording.errors import BagError
from bacal_core.recording.reader import Bag
from bacal_core.recording.storage import (is_service_event, SERVICE_EVENT_TOPIC,
                                          SERVICE_EVENT_TYPE)
from bacal_core.tools.cli import ArgumentParser

#: Width of the field names in the text form (``ros2 bag info``'s column).
COLUMN = 19


def describe(path: Path) -> dict[str, Any]:
    """Return the description of a recording (the ``--json`` object, module docstring).

    Raises
    ------
    BagError
        When the recording cannot be read, naming the path and the problem.
    """
    with Bag(path) as bag:
        topics = bag.topics
        span = bag.time_range
        base = bag.path if bag.path.is_dir() else bag.path.parent
        desc: dict[str, Any] = {
            'path': str(bag.path),
            'storage': bag.storage_identifier,
            'ros_distro': bag.ros_distro,
            'files': [str(f.relative_to(base)) for f in bag.files],
            'size_bytes': sum(f.stat().st_size for f in bag.files),
            'start_ns': None if span is None else span.start_ns,
            'end_ns': None if span is None else span.end_ns,
            'duration_s': 0.0 if span is None else (span.end_ns - span.start_ns) / 1e9,
            'messages': sum(t.message_count for t in topics.values()),
            'topics': {name: {'type': t.type_name, 'count': t.message_count}
                       for name, t in sorted(topics.items())},
            'serialization_formats': {name: t.serialization_format
                                      for name, t in sorted(topics.items())},
            'services': {},
            'warnings': list(bag.warnings),
        }
    for name, t in sorted(topics.items()):
        if is_service_event(name, t.type_name):
            desc['services'][name[:-len(SERVICE_EVENT_TOPIC)]] = {
                'type': t.type_name[:-len(SERVICE_EVENT_TYPE)], 'count': t.message_count}
    return desc


def format_size(size: int) -> str:
    """Return a byte count as ``ros2 bag info`` prints it (``12 B``, ``1.5 KiB``, ...)."""
    value, unit = float(size), 0
    units = ('B', 'KiB', 'MiB', 'GiB', 'TiB')
    while value >= 1024 and unit < len(units) - 1:
        value /= 1024
        unit += 1
    return f'{value:.0f} {units[unit]}' if unit == 0 else f'{value:.1f} {units[unit]}'


def format_time(t_ns: int) -> str:
    """Return a time since the epoch as ``ros2 bag info`` prints it (local time)."""
    sec, nsec = divmod(t_ns, 1_000_000_000)
    local = time.localtime(sec)
    date = time.strftime('%b ', local) + f'{local.tm_mday:2d}' + time.strftime(' %Y', local)
    return f'{date} {time.strftime("%H:%M:%S", local)}.{nsec:09d} ({sec}.{nsec:09d})'


def format_text(desc: dict[str, Any]) -> str:
    """Return the ``ros2 bag info`` form of a description."""
    pad = ' ' * COLUMN
    services = desc['services']
    plain = {n: t for n, t in desc['topics'].items() if not is_service_event(n, t['type'])}
    span_ns = 0 if desc['start_ns'] is None else desc['end_ns'] - desc['start_ns']
    lines = ['', 'Files:             ' + ('\n' + pad).join(desc['files']),
             f'Bag size:          {format_size(desc["size_bytes"])}',
             f'Storage id:        {desc["storage"]}',
             f'ROS Distro:        {desc["ros_distro"] or "unknown"}',
             f'Duration:          {span_ns // 1_000_000_000}.{span_ns % 1_000_000_000:09d}s']
    if desc['start_ns'] is None:
        lines += ['Start:             none (no messages)', 'End:               none']
    else:
        lines += [f'Start:             {format_time(desc["start_ns"])}',
                  f'End:               {format_time(desc["end_ns"])}']
    lines.append(f'Messages:          {sum(t["count"] for t in plain.values())}')
    formats = desc['serialization_formats']
    rows = [f'Topic: {n} | Type: {t["type"]} | Count: {t["count"]} | Serialization Format: '
            f'{formats[n]}' for n, t in plain.items()]
    lines.append('Topic information: ' + ('\n' + pad).join(rows))
    lines.append(f'Service:           {len(services)}')
    rows = [f'Service: {n} | Type: {s["type"]} | Event Count: {s["count"]} | Serialization '
            f'Format: {formats[n + SERVICE_EVENT_TOPIC]}' for n, s in services.items()]
    lines.append('Service information: ' + ('\n' + pad + '  ').join(rows))
    return '\n'.join(lines) + '\n'


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = ArgumentParser(
        prog='info', description='Describe a rosbag2 recording (MCAP or sqlite3, split or not) '
        "as 'ros2 bag info' does: topics, types and message counts from the data, duration, "
        'storage.')
    parser.add_argument('bag', type=Path, help='rosbag2 directory, or a .mcap or .db3 file')
    parser.add_argument('--json', action='store_true',
                        help='print one JSON object (topics: {name: {type, count}}, ...)')
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        desc = describe(args.bag)
    except BagError as exc:
        print(f'info: {exc}', file=sys.stderr)
        return 3
    if args.json:
        print(json.dumps(desc, indent=2))
    else:
        sys.stdout.write(format_text(desc))
    return 0


if __name__ == '__main__':
    sys.exit(main())
