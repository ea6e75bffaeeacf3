"""What the estimator records of its decisions: dwell records and run inputs, made and read here.

Two YAML-in-String streams (docs/DESIGN.md §5):

- ``/bacal/estimator/dwells``: one `DwellRecord` per candidate dwell, accepted or rejected
  (`DwellRecord.to_yaml`, parsed by `DwellRecord.from_dict`); replay's ``--dwells`` file is a
  list of the same mappings.
- ``/bacal/estimator/run_inputs`` (transient-local history): one `RunInput` per decision input
  that is in no stamped message: the parameters in effect, the time a face change took effect,
  the first data message of each stream, each estimate's dwells and each reset. Replay parses
  them with `RunInput.parse` to reproduce the live run.
"""

from dataclasses import dataclass
import math
from typing import Any, Sequence

import numpy as np
import yaml

from bacal_core.files.yamlio import plain
from bacal_core.run.dwell import Dwell
from bacal_core.units import ARCSEC


class RecordError(ValueError):
    """A dwell record or run-input entry that does not follow its schema; names the key."""


@dataclass(frozen=True)
class DwellRecord:
    """
    One candidate dwell, accepted or rejected, with everything the run decided on.

    Attributes
    ----------
    index : int
        Sequence number of the candidate in the run (0, 1, ...).
    face : int
        Face the block was on.
    accepted : bool
        True when the dwell goes to the estimator.
    reason : str
        Why it was rejected ('' when accepted).
    t_start, t_end : float
        Span of the averaged windows [s] (the planned interval when none were averaged).
    phi, phi_std : float
        Mean and scatter of the table readings over that span [rad] (NaN when unavailable).
    y : numpy.ndarray or None
        (3,) mean instrument output [m/s²].
    cov : numpy.ndarray or None
        (3, 3) covariance of ``y`` [(m/s²)²].
    n_windows, n_angles : int
        Accelerometer windows and table readings averaged.
    variance_ratio : tuple of float
        Per channel scatter of the window means over the mean reported variance (empty when
        fewer than two windows).
    plan_index : int or None
        Planned position this dwell completed, None when off the plan or rejected.
    """

    index: int
    face: int
    accepted: bool
    reason: str
    t_start: float
    t_end: float
    phi: float
    phi_std: float
    y: np.ndarray | None
    cov: np.ndarray | None
    n_windows: int
    n_angles: int
    variance_ratio: tuple[float, ...]
    plan_index: int | None

    def to_dwell(self) -> Dwell:
        """Return the accepted dwell as the estimator's `Dwell`."""
        if not self.accepted or self.y is None or self.cov is None:
            raise ValueError(f'dwell {self.index} was rejected ({self.reason}); it has no Dwell')
        return Dwell(face=self.face, phi=self.phi, y=self.y, cov=self.cov, t_start=self.t_start,
                     t_end=self.t_end, phi_std=self.phi_std, n_samples=self.n_windows)

    def to_dict(self) -> dict[str, Any]:
        """Return the record as plain types (YAML): angles in deg and arcsec, y in m/s²."""
        return {
            'index': self.index, 'face': self.face, 'accepted': self.accepted,
            'reason': self.reason, 't_start': self.t_start, 't_end': self.t_end,
            'phi_deg': math.degrees(self.phi) if math.isfinite(self.phi) else None,
            'phi_std_arcsec': self.phi_std / ARCSEC if math.isfinite(self.phi_std) else None,
            'y_mps2': None if self.y is None else [float(v) for v in self.y],
            'cov_mps2_sq': None if self.cov is None else [[float(v) for v in row]
                                                          for row in self.cov],
            'n_windows': self.n_windows, 'n_angles': self.n_angles,
            'variance_ratio': list(self.variance_ratio), 'plan_index': self.plan_index,
        }

    def to_yaml(self) -> str:
        """Return the ``/bacal/estimator/dwells`` message text of the record."""
        return yaml.safe_dump(plain(self.to_dict()), sort_keys=False)

    @classmethod
    def from_dict(cls, doc: Any) -> 'DwellRecord':
        """Return the record of a `to_dict` mapping; `RecordError` names a missing key."""
        if not isinstance(doc, dict):
            raise RecordError(f'dwell record: expected a mapping, got {type(doc).__name__}')
        missing = [k for k in ('index', 'face', 'accepted', 'reason', 't_start', 't_end',
                               'phi_deg', 'phi_std_arcsec', 'y_mps2', 'cov_mps2_sq',
                               'n_windows', 'n_angles', 'variance_ratio', 'plan_index')
                   if k not in doc]
        if missing:
            raise RecordError(f'dwell record: missing {", ".join(missing)}')
        phi, phi_std = doc['phi_deg'], doc['phi_std_arcsec']
        return cls(index=int(doc['index']), face=int(doc['face']),
                   accepted=bool(doc['accepted']), reason=str(doc['reason']),
                   t_start=float(doc['t_start']), t_end=float(doc['t_end']),
                   phi=math.nan if phi is None else math.radians(phi),
                   phi_std=math.nan if phi_std is None else phi_std * ARCSEC,
                   y=None if doc['y_mps2'] is None else np.array(doc['y_mps2'], dtype=float),
                   cov=None if doc['cov_mps2_sq'] is None
                   else np.array(doc['cov_mps2_sq'], dtype=float),
                   n_windows=int(doc['n_windows']), n_angles=int(doc['n_angles']),
                   variance_ratio=tuple(float(v) for v in doc['variance_ratio']),
                   plan_index=None if doc['plan_index'] is None else int(doc['plan_index']))


def format_dwell_records(records: Sequence[DwellRecord]) -> str:
    """Return a dwell-record file (replay's ``--dwells``): the records as one YAML list."""
    return yaml.safe_dump([plain(r.to_dict()) for r in records], sort_keys=False)


#: Run-input kinds and the fields each carries besides ``kind`` and ``stamp_ns``.
RUN_INPUT_FIELDS: dict[str, tuple[str, ...]] = {
    'parameters': ('parameters',), 'face': ('face',), 'first_data': ('stream',),
    'estimate': ('dwells',), 'reset': (), 'resume': ('dwells',)}


@dataclass(frozen=True)
class RunInput:
    """
    One ``/bacal/estimator/run_inputs`` entry.

    Attributes
    ----------
    kind : str
        One of `RUN_INPUT_FIELDS`.
    stamp_ns : int
        When it took effect [ns, node clock]; for ``first_data`` the message stamp.
    parameters : dict or None
        ``parameters``: every estimator parameter in effect (name → value).
    face : int or None
        ``face``: the face that took effect.
    stream : str or None
        ``first_data``: ``'angle'`` or ``'accel'``.
    reason : str or None
        ``estimate``: why it was made (optional).
    dwells : tuple of int or None
        ``estimate``: indices of the dwell records it used; ``resume`` (a restarted estimator):
        indices of the records it took back from its journal.
    """

    kind: str
    stamp_ns: int
    parameters: dict[str, Any] | None = None
    face: int | None = None
    stream: str | None = None
    reason: str | None = None
    dwells: tuple[int, ...] | None = None

    def to_yaml(self) -> str:
        """Return the message text: ``kind``, ``stamp_ns`` and the fields of the kind."""
        entry: dict[str, Any] = {'kind': self.kind, 'stamp_ns': self.stamp_ns}
        if self.reason is not None:
            entry['reason'] = self.reason
        for name in RUN_INPUT_FIELDS[self.kind]:
            entry[name] = getattr(self, name)
        return yaml.safe_dump(plain(entry), sort_keys=False)

    @classmethod
    def parse(cls, text: str) -> 'RunInput':
        """Return the entry of a message text; `RecordError` when it is not one."""
        try:
            entry = yaml.safe_load(text)
        except yaml.YAMLError:
            entry = None
        if not isinstance(entry, dict) or entry.get('kind') not in RUN_INPUT_FIELDS:
            raise RecordError('not a run-input entry (no known kind)')
        kind = entry['kind']
        missing = [k for k in ('stamp_ns', *RUN_INPUT_FIELDS[kind]) if k not in entry]
        if missing or isinstance(entry['stamp_ns'], bool) or \
                not isinstance(entry['stamp_ns'], int):
            what = ', '.join(missing) or 'an integer stamp_ns'
            raise RecordError(f'{kind} entry without {what}')
        dwells = entry.get('dwells')
        return cls(kind=kind, stamp_ns=entry['stamp_ns'],
                   parameters=dict(entry['parameters'] or {}) if kind == 'parameters' else None,
                   face=int(entry['face']) if kind == 'face' else None,
                   stream=str(entry['stream']) if kind == 'first_data' else None,
                   reason=entry.get('reason'),
                   dwells=tuple(int(i) for i in dwells or ())
                   if kind in ('estimate', 'resume') else None)
