"""The ``/bacal/run/status`` message: run state and plan progress, made and parsed here.

The run logic makes a `RunStatus` (`RunLogic.status`), the estimator node adds its own fields
(``estimates``, ``level_arcsec``, ``error``, ``clock_stalled_s``) and publishes
`RunStatus.to_yaml`; the operator's views (``bacal_bringup.progress``, the run and demo
sessions) read it back with `RunStatus.parse`. Keys of the YAML, in order: ``state``, ``time``
[s], ``face``, ``face_request``, ``plan``, ``positions_done`` and ``positions_total`` (face →
count), ``current_angle_deg``, ``next_angle_deg``, ``dwell_countdown_s``, ``eta_s`` [s],
``dwells_accepted``, ``dwells_rejected``, ``last_dwell`` ({index, face, accepted, reason}),
``warnings`` (counter name → count), then the node's fields when set. A reader keeps keys it
does not know in ``extra``.
"""

from dataclasses import dataclass, field
from typing import Any, Mapping

import yaml

from bacal_core.files.yamlio import plain

REQUIRED_KEYS = ('state', 'face', 'positions_done', 'positions_total')


class StatusError(ValueError):
    """A status message that cannot be read; the message names the key and the value."""


@dataclass(frozen=True)
class RunStatus:
    """
    One status of a run.

    Attributes
    ----------
    state : str
        ``waiting_for_data``, ``no_face``, ``moving``, ``waiting_for_move``, ``settling``,
        ``averaging`` or ``complete``.
    face : int
        Face in effect (0: not mounted).
    face_request : int or None
        Face the plan needs now (0 when complete).
    done, total : dict of int to int
        Positions done and planned per face.
    time : float or None
        Time the logic has processed up to [s], None before any data.
    plan : str or None
        Plan name.
    current_angle_deg, next_angle_deg : float or None
        Last table reading and the next planned angle [deg].
    dwell_countdown_s, eta_s : float or None
        Time left in the settling or averaging phase, and to the end of the plan [s].
    accepted, rejected : int or None
        Dwell records accepted and rejected so far.
    last_dwell : dict or None
        ``index``, ``face``, ``accepted``, ``reason`` of the latest dwell record.
    warnings : dict of str to int
        Counter name → count.
    estimates : int or None
        (node) Estimates made.
    level_arcsec : list of float or None
        (node) Level readings in effect [arcsec].
    error : str or None
        (node) The last estimate's failure.
    clock_stalled_s : float or None
        (node, on sim time) Wall seconds ``/clock`` has not advanced, while that is longer
        than the node's ``clock_stall_s``; None while it runs.
    extra : dict
        Keys a reader did not know.
    """

    state: str
    face: int
    face_request: int | None
    done: dict[int, int]
    total: dict[int, int]
    time: float | None = None
    plan: str | None = None
    current_angle_deg: float | None = None
    next_angle_deg: float | None = None
    dwell_countdown_s: float | None = None
    eta_s: float | None = None
    accepted: int | None = None
    rejected: int | None = None
    last_dwell: dict[str, Any] | None = None
    warnings: dict[str, int] = field(default_factory=dict)
    estimates: int | None = None
    level_arcsec: list[float] | None = None
    error: str | None = None
    clock_stalled_s: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def positions_done(self) -> int:
        """Return the positions done over both faces."""
        return sum(self.done.values())

    @property
    def positions_total(self) -> int:
        """Return the planned positions over both faces."""
        return sum(self.total.values())

    def to_dict(self) -> dict[str, Any]:
        """Return the status as the plain mapping of the message (module text)."""
        out: dict[str, Any] = {
            'state': self.state, 'time': self.time, 'face': self.face,
            'face_request': self.face_request, 'plan': self.plan,
            'positions_done': dict(self.done), 'positions_total': dict(self.total),
            'current_angle_deg': self.current_angle_deg, 'next_angle_deg': self.next_angle_deg,
            'dwell_countdown_s': self.dwell_countdown_s, 'eta_s': self.eta_s,
            'dwells_accepted': self.accepted, 'dwells_rejected': self.rejected,
            'last_dwell': self.last_dwell, 'warnings': dict(self.warnings)}
        for key in ('estimates', 'level_arcsec', 'error', 'clock_stalled_s'):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        out.update(self.extra)
        return plain(out)

    def to_yaml(self) -> str:
        """Return the ``/bacal/run/status`` message text."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    @classmethod
    def parse(cls, text: str) -> 'RunStatus':
        """Parse the YAML of one status message; `StatusError` names a bad key."""
        try:
            raw = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise StatusError(f'status is not valid YAML: {exc}') from exc
        if not isinstance(raw, dict):
            raise StatusError(f'status: expected a mapping, got {type(raw).__name__}')
        return cls.from_dict(raw)

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any]) -> 'RunStatus':
        """Return the status of a parsed message mapping; `StatusError` names a bad key."""
        missing = [k for k in REQUIRED_KEYS if k not in raw]
        if missing:
            raise StatusError(f'status: missing {", ".join(missing)}')
        if not isinstance(raw['state'], str):
            raise StatusError(f'state: expected a string, got {raw["state"]!r}')
        face = raw['face']
        if face not in (0, 1, 2):
            raise StatusError(f'face: expected 0, 1 or 2, got {face!r}')
        request = raw.get('face_request')
        if request not in (None, 0, 1, 2):
            raise StatusError(f'face_request: expected 0, 1 or 2, got {request!r}')
        warnings = raw.get('warnings') or {}
        if not isinstance(warnings, dict):
            raise StatusError(f'warnings: expected a mapping name → count, got {warnings!r}')
        last = raw.get('last_dwell')
        if last is not None and not isinstance(last, dict):
            raise StatusError(f'last_dwell: expected a mapping or null, got {last!r}')
        level = raw.get('level_arcsec')
        if level is not None and not isinstance(level, list):
            raise StatusError(f'level_arcsec: expected a list or null, got {level!r}')
        accepted = _optional_number(raw, 'dwells_accepted')
        rejected = _optional_number(raw, 'dwells_rejected')
        estimates = _optional_number(raw, 'estimates')
        return cls(
            state=raw['state'], face=face, face_request=request,
            done=_count_map(raw['positions_done'], 'positions_done'),
            total=_count_map(raw['positions_total'], 'positions_total'),
            time=_optional_number(raw, 'time'),
            plan=_optional_string(raw, 'plan'),
            current_angle_deg=_optional_number(raw, 'current_angle_deg'),
            next_angle_deg=_optional_number(raw, 'next_angle_deg'),
            dwell_countdown_s=_optional_number(raw, 'dwell_countdown_s'),
            eta_s=_optional_number(raw, 'eta_s'),
            accepted=None if accepted is None else int(accepted),
            rejected=None if rejected is None else int(rejected),
            last_dwell=last,
            warnings={str(k): int(v) for k, v in warnings.items()},
            estimates=None if estimates is None else int(estimates),
            level_arcsec=None if level is None else [float(v) for v in level],
            error=_optional_string(raw, 'error'),
            clock_stalled_s=_optional_number(raw, 'clock_stalled_s'),
            extra={k: v for k, v in raw.items() if k not in _KEYS})


_KEYS = {'state', 'time', 'face', 'face_request', 'plan', 'positions_done', 'positions_total',
         'current_angle_deg', 'next_angle_deg', 'dwell_countdown_s', 'eta_s', 'dwells_accepted',
         'dwells_rejected', 'last_dwell', 'warnings', 'estimates', 'level_arcsec', 'error',
         'clock_stalled_s'}


def _count_map(value: Any, key: str) -> dict[int, int]:
    if not isinstance(value, dict):
        raise StatusError(f'{key}: expected a mapping face → count, got {value!r}')
    out = {}
    for face, count in value.items():
        try:
            f = int(face)
        except (TypeError, ValueError):
            raise StatusError(f'{key}: face {face!r} is not an integer') from None
        if isinstance(count, bool) or not isinstance(count, int) or count < 0:
            raise StatusError(f'{key}[{face}]: expected a count >= 0, got {count!r}')
        out[f] = count
    return out


def _optional_number(status: Mapping[str, Any], key: str) -> float | None:
    value = status.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise StatusError(f'{key}: expected a number or null, got {value!r}')
    return float(value)


def _optional_string(status: Mapping[str, Any], key: str) -> str | None:
    value = status.get(key)
    if value is not None and not isinstance(value, str):
        raise StatusError(f'{key}: expected a string or null, got {value!r}')
    return value
