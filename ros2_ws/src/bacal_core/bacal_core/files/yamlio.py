"""YAML plumbing shared by every file and text schema: plain values, atomic writes, one loader.

A *source* is what every reader of a document accepts: a `pathlib.Path` is a file; a `str` is
YAML text when it contains a newline and a file path otherwise (one rule for every reader, so a
document never parses as its own file name or a file name as a document).
"""

import os
from pathlib import Path
import tempfile
from typing import Any

import yaml

Source = str | Path


class YamlSourceError(ValueError):
    """A source that cannot be read or parsed; the message names the file (or ``<what> text``)."""


def plain(value: Any) -> Any:
    """
    Return ``value`` as YAML-safe types.

    Parameters
    ----------
    value : Any
        Nested dicts, lists, tuples, numpy arrays and numpy scalars.

    Returns
    -------
    Any
        Dicts (keys as str, integer keys kept), lists and Python scalars.
    """
    if isinstance(value, dict):
        return {k if isinstance(k, int) else str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if hasattr(value, 'tolist'):
        return plain(value.tolist())
    if hasattr(value, 'item'):
        return value.item()
    return value


def write_atomically(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a synced temporary file: no reader sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', dir=path.parent)
    try:
        os.fchmod(fd, 0o644)
        with os.fdopen(fd, 'w') as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_source(source: Source, what: str) -> tuple[str, str]:
    """
    Return the text of a source and the name to use for it in messages.

    Parameters
    ----------
    source : str or Path
        A path, or YAML text (see the module text).
    what : str
        What the document is (``'truth'``, ``'parameter'``), for the messages.

    Returns
    -------
    text, name : str
        The text; the file path, or ``'<what> text'``.

    Raises
    ------
    YamlSourceError
        ``<path>: no such <what> file`` or ``<path>: cannot read the <what> file: <why>``.
    """
    if isinstance(source, str) and '\n' in source:
        return source, f'{what} text'
    path = Path(source)
    try:
        return path.read_text(encoding='utf-8'), str(path)
    except FileNotFoundError:
        raise YamlSourceError(f'{path}: no such {what} file') from None
    except (OSError, UnicodeDecodeError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise YamlSourceError(f'{path}: cannot read the {what} file: {why}') from None


def parse_yaml(text: str, name: str) -> Any:
    """Return the parsed ``text``; `YamlSourceError` ``<name>: not valid YAML: <why>``."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise YamlSourceError(f'{name}: not valid YAML: {str(exc).splitlines()[0]}') from None


def load_yaml(source: Source, what: str) -> tuple[Any, str]:
    """Return the parsed YAML of a source and its name (see `read_source`, `parse_yaml`)."""
    text, name = read_source(source, what)
    return parse_yaml(text, name), name


def load_mapping(source: Source, what: str) -> tuple[dict[str, Any], str]:
    """Return the YAML mapping of a source and its name; `YamlSourceError` when not a mapping."""
    doc, name = load_yaml(source, what)
    if not isinstance(doc, dict):
        raise YamlSourceError(f'{name}: expected a YAML mapping, got {type(doc).__name__}')
    return doc, name
