"""YAML plumbing shared by every file and text schema: plain values, atomic writes, one loader.

A *source* is what every reader of a document accepts: a `pathlib.Path` is a file; a `str` is
YAML text when it contains a newline and a file path otherwise (one rule for every reader, so a
document never parses as its own file name or a file name as a document).
"""

import os
from pathlib import Path
import re
import reprlib
import tempfile
from typing import Any

import yaml

Source = str | Path

#: Deepest nesting `parse_yaml` accepts: flow brackets, and block indentation in columns (the
#: pure-Python loader's time grows with the square of the depth: 900 levels take seconds).
MAX_FLOW_DEPTH = 64
MAX_INDENT = 128
_FLOW = re.compile(r'[\[\]{}]')
_DEEP_BLOCK = re.compile(r'^(?:[ \t]|[-?:][ \t])' + f'{{{MAX_INDENT + 1}}}', re.MULTILINE)


class YamlSourceError(ValueError):
    """A source that cannot be read or parsed; the message names the file (or ``<what> text``)."""


class _Brief(reprlib.Repr):
    """`reprlib.Repr` that also bounds integers too long to print (Python refuses 4300 digits)."""

    def __init__(self) -> None:
        super().__init__()
        self.maxlevel = 2
        self.maxdict = self.maxlist = self.maxtuple = self.maxset = 10
        self.maxstring = self.maxother = 80
        self.maxlong = 40

    def repr_int(self, x: int, level: int) -> str:
        if x.bit_length() > 128:
            return f'<integer of {x.bit_length()} bits>'
        return super().repr_int(x, level)


_BRIEF = _Brief()


def brief(value: Any) -> str:
    """
    Return a bounded ``repr`` of a parsed value, for messages that quote it.

    Nesting, long containers and long strings are cut (``...``), so a message stays one short
    line and costs little even for a YAML alias bomb (shared lists nested many levels deep).
    """
    return _BRIEF.repr(value)


class _SafeLoader(getattr(yaml, 'CSafeLoader', yaml.SafeLoader)):  # type: ignore[misc]
    """The safe loader; a scalar its constructor cannot turn into a value is a YAML error.

    Its parser is libyaml's where PyYAML has it (some ten times faster than PyYAML's own).
    PyYAML's constructors raise plain Python errors for some values that match a tag but not
    its form (``!!timestamp 0.1`` an AttributeError, ``!!int`` of 5000 digits a ValueError);
    here they become a `yaml.constructor.ConstructorError` naming the line, tag and value.
    """

    def construct_object(self, node: yaml.Node, deep: bool = False) -> Any:
        try:
            return super().construct_object(node, deep)
        except yaml.YAMLError:
            raise
        except (ValueError, OverflowError, AttributeError, TypeError, IndexError,
                KeyError) as exc:
            value = brief(node.value) if isinstance(node, yaml.ScalarNode) else 'a collection'
            why = (str(exc).splitlines()[0] if isinstance(exc, (ValueError, OverflowError))
                   and str(exc) else 'not of the form the tag needs')
            raise yaml.constructor.ConstructorError(
                None, None, f'line {node.start_mark.line + 1}: cannot read {value} as '
                f'{node.tag.rsplit(":", 1)[-1]} ({why})', node.start_mark) from None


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
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise YamlSourceError(f'{brief(str(path))}: cannot read the {what} file: {why}') from None


def parse_yaml(text: str, name: str) -> Any:
    """
    Return the parsed ``text``; `YamlSourceError` ``<name>: not valid YAML: <why>``.

    Besides malformed YAML this refuses nesting deeper than `MAX_FLOW_DEPTH` flow levels or
    indented beyond column `MAX_INDENT` (the loader would take seconds), and what the safe
    loader turns into a Python error: an integer of more digits than Python converts, an
    impossible date.
    """
    _check_depth(text, name)
    try:
        return yaml.load(text, Loader=_SafeLoader)  # noqa: S506: a SafeLoader subclass
    except yaml.YAMLError as exc:
        why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise YamlSourceError(f'{name}: not valid YAML: {why}') from None
    except RecursionError:
        raise YamlSourceError(f'{name}: not valid YAML: nested too deeply') from None
    except (ValueError, OverflowError) as exc:
        why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise YamlSourceError(f'{name}: not valid YAML: a value cannot be read: {why}') from None


def _check_depth(text: str, name: str) -> None:
    depth = 0
    for match in _FLOW.finditer(text):
        depth = depth + 1 if match.group() in '[{' else max(depth - 1, 0)
        if depth > MAX_FLOW_DEPTH:
            raise YamlSourceError(f'{name}: not valid YAML: flow collections nested deeper than '
                                  f'{MAX_FLOW_DEPTH} levels (at offset {match.start()})')
    deep = _DEEP_BLOCK.search(text)
    if deep is not None:
        line = text.count('\n', 0, deep.start()) + 1
        raise YamlSourceError(f'{name}: not valid YAML: line {line} is indented beyond column '
                              f'{MAX_INDENT} (nested too deeply)')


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
