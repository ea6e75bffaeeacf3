"""The estimator's run journal: what a restarted estimator needs to resume without losing a dwell.

The estimator rewrites ``<output_dir>/run_journal.yaml`` atomically (`write_atomically`: a
reader sees the old or the new file, never half of one) each time a dwell is closed and each
time ``level_arcsec`` is set: every dwell record of the run (accepted and rejected, so a
restarted node numbers its next records as the live run would), the ``level_arcsec`` history
and the run settings and plan they were made under. A restarted estimator (``resume: true``)
reads it back with `read_journal`, which refuses a journal made under other run settings or
another plan, naming the first that differs.

Why a file and not the estimator's own transient-local topics: the history of a
transient-local publisher lives in the publishing process, so it dies with the estimator; the
recorder's copy may be gone too (it can die as well, and it records what it heard, not what
the estimator decided). The file is as durable as the calibration it precedes.

Pure module: no rclpy.
"""

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

from bacal_core.files.yamlio import plain, write_atomically
from bacal_core.run.records import DwellRecord, RecordError

#: File name of the journal in the estimator's ``output_dir``.
JOURNAL_FILE = 'run_journal.yaml'
#: The ``format`` key of the journal.
JOURNAL_FORMAT = 'bacal-run-journal/1'


class JournalError(ValueError):
    """A journal that cannot be resumed from; the message names the file and the problem."""


@dataclass(frozen=True)
class Journal:
    """What a run journal holds.

    Attributes
    ----------
    settings : dict
        The run-group parameters and the plan name the records were made under.
    records : list of DwellRecord
        Every dwell record of the run, in the order they were made.
    level_history : list of dict
        Each ``level_arcsec`` set during the run (``stamp_ns``, ``level_arcsec``).
    """

    settings: dict[str, Any]
    records: list[DwellRecord] = field(default_factory=list)
    level_history: list[dict[str, Any]] = field(default_factory=list)

    @property
    def accepted(self) -> list[DwellRecord]:
        """Return the accepted records."""
        return [r for r in self.records if r.accepted]

    def to_yaml(self) -> str:
        """Return the journal's text."""
        return yaml.safe_dump(plain({
            'format': JOURNAL_FORMAT, 'settings': self.settings,
            'level_history': self.level_history,
            'records': [r.to_dict() for r in self.records]}), sort_keys=False)


def write_journal(path: Path, journal: Journal) -> None:
    """Write ``journal`` to ``path`` atomically; OSError (disk full, ...) goes to the caller."""
    write_atomically(Path(path), journal.to_yaml())


def read_journal(path: Path, settings: Mapping[str, Any]) -> Journal:
    """
    Read a journal written under ``settings``.

    Parameters
    ----------
    path : Path
        The journal file.
    settings : mapping
        The run-group parameters and plan in effect now; the journal's must be equal.

    Raises
    ------
    JournalError
        When the file cannot be read, is not a journal, holds a malformed record or was
        written under other settings (naming the first that differs, both values).
    """
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise JournalError(f'{path}: cannot read ({exc.strerror})') from None
    except yaml.YAMLError as exc:
        raise JournalError(f'{path}: not valid YAML ({exc})') from None
    if not isinstance(doc, dict) or doc.get('format') != JOURNAL_FORMAT:
        raise JournalError(f'{path}: not a run journal (format {JOURNAL_FORMAT!r} expected)')
    stored = doc.get('settings')
    if not isinstance(stored, dict):
        raise JournalError(f'{path}: settings must be a mapping, got {stored!r}')
    now = plain(dict(settings))
    for name in sorted(set(stored) | set(now)):
        if stored.get(name) != now.get(name):
            raise JournalError(f'{path}: written with {name}={stored.get(name)!r}, now '
                               f'{name}={now.get(name)!r}; a journal resumes only the run it '
                               'was written for')
    entries = doc.get('records')
    history = doc.get('level_history') or []
    if not isinstance(entries, list) or not isinstance(history, list):
        raise JournalError(f'{path}: records and level_history must be lists')
    try:
        records = [DwellRecord.from_dict(e) for e in entries]
    except (RecordError, TypeError, ValueError) as exc:
        raise JournalError(f'{path}: {exc}') from None
    indices = [r.index for r in records]
    if indices != list(range(len(records))):
        raise JournalError(f'{path}: record indices {indices[:10]} are not 0, 1, 2, ...')
    return Journal(dict(stored), records, [dict(h) for h in history])


def journal_settings(values: Mapping[str, Any], names: Sequence[str]) -> dict[str, Any]:
    """Return the settings a journal is tied to: ``plan`` and the ``names`` of ``values``."""
    return plain({'plan': values['plan'], **{n: values[n] for n in names}})
