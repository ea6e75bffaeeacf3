"""Message definitions and type hashes of installed ROS interfaces, for writing recordings.

rosbag2 stores each topic's type as a ``ros2msg`` schema (the ``.msg`` text with its
dependencies appended) and its RIHS01 type description hash. Both come from the interface files
a ROS package installs: ``<prefix>/share/<pkg>/msg/<Type>.msg`` and ``<Type>.json``, for the
first prefix of ``AMENT_PREFIX_PATH`` whose ament index
(``share/ament_index/resource_index/packages/<pkg>``) lists the package. That directory layout is
all the ament index is, so it is read here directly, without ROS.
"""

import json
import os
from pathlib import Path
import re

SEPARATOR = '=' * 80 + '\n'

_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
               'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'}


def split_type(type_name: str) -> tuple[str, str]:
    """Return ``(package, Type)`` of ``pkg/msg/Type`` or ``pkg/Type``; ValueError otherwise."""
    parts = type_name.split('/')
    if len(parts) == 3 and parts[1] == 'msg':
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise ValueError(f'type_name {type_name!r} is not pkg/msg/Type or pkg/Type')


def ros_type_name(schema_name: str) -> str:
    """Return the rosbag2 type name (``pkg/msg/Type``) of an MCAP schema name."""
    parts = schema_name.split('/')
    if len(parts) == 2:
        return f'{parts[0]}/msg/{parts[1]}'
    return schema_name


def package_share(package: str) -> Path:
    """Return ``<prefix>/share/<package>`` of the first ``AMENT_PREFIX_PATH`` prefix having it.

    Raises
    ------
    ValueError
        When no prefix's ament index lists the package (naming the prefixes searched).
    """
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    for prefix in prefixes:
        share = Path(prefix) / 'share'
        if (share / 'ament_index' / 'resource_index' / 'packages' / package).is_file():
            return share / package
    searched = ', '.join(prefixes) if prefixes else 'none: AMENT_PREFIX_PATH is not set'
    raise ValueError(f'package {package!r} is not installed (ament index of the prefixes '
                     f'searched: {searched})')


def interface_file(type_name: str, suffix: str) -> Path:
    """Return the installed ``msg/<Type><suffix>`` file of a message type.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type`` (or ``pkg/Type``).
    suffix : str
        ``'.msg'`` (definition) or ``'.json'`` (type description with hashes).

    Raises
    ------
    ValueError
        When the package or the file is not installed; the message names the type and where
        it was looked for.
    """
    package, name = split_type(type_name)
    try:
        share = package_share(package)
    except ValueError as exc:
        raise ValueError(f'type_name {type_name!r}: {exc}') from None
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
        package, _ = split_type(name)
        text = interface_file(name, '.msg').read_text()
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
    package, name = split_type(type_name)
    path = interface_file(type_name, '.json')
    full = f'{package}/msg/{name}'
    for entry in json.loads(path.read_text()).get('type_hashes', []):
        if entry.get('type_name') == full:
            return str(entry['hash_string'])
    raise ValueError(f'type_name {type_name!r}: {path} lists no hash for {full}')
