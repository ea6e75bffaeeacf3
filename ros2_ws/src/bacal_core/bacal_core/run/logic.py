"""Run logic of a calibration run, identical live (estimator node) and in replay.

Inputs are three streams: table readings (stamp, φ, φ̇), accelerometer windows (stamp, mean y over
the window ending at the stamp, covariance of that mean) and face changes (time, face). The logic
depends only on these contents and stamps, never on the order in which the streams arrive nor on
a clock: events are buffered and released in stamp order once both data streams have passed them
by ``reorder_horizon_s`` (the watermark); an event older than what was already released is late
(counted and dropped; a late face change is applied at the release time).

A dwell: the table stays within ``still_tolerance_arcsec`` of the first still reading (and below
``still_velocity_arcsec_s``) for ``settle_s``, then for ``dwell_s`` of averaging ``[t_a, t_b]``.
The dwell's y is the mean of the accelerometer windows lying wholly inside ``[t_a, t_b]``
(window k spans the previous window's stamp to its own: windows are contiguous), its angle the
mean of the table readings over exactly the span of those windows. It is closed when the first
event after ``t_b`` is released, i.e. when both streams have passed its end. The windows must
cover ``min_coverage`` of ``dwell_s``; a step between stamps longer than twice the median step is
a gap in the stream (a link lost), and the window after it covers one median step, not the gap.

Table readings may pause for ``max_angle_gap_s`` or for the part of the dwell the windows may
miss, ``(1 - min_coverage) dwell_s``, whichever is longer: the readings on both sides of a pause
show the table at the dwell angle, and a turn during it would move the window means by far more
than the window-variance test allows (a 5 arcsec turn is tens of ug on the tilted channels). A
fixed few seconds would instead reject dwells whenever the polling stalls for a moment of wall
time on a stand simulated many times faster than real time.

Covariance of the dwell mean: with n windows, reported covariances C_k and window means y_k,
the reported covariance of the mean is mean(C_k)/n, the observed one cov(y_k)/n. Their per-channel
ratio r = var(y_k)/mean(C_k)_ii follows χ²(n−1)/(n−1) when the windows are what they claim; a
ratio outside the two-sided ``variance_alpha`` quantiles rejects the dwell (window variance out
of family). Accepted dwells carry mean(C_k)/n scaled per channel by r: the variance the scatter
of the windows shows (unbiased, n − 1 degrees of freedom), with the correlation of the channels
the device reports. That is the white part only: `bacal_core.method.noise` pools it over the
dwells of the run and adds the flicker floor B (docs/method.md §6.1: σ²(T) = N²/T + B²), which
the scatter of windows within one dwell cannot see, as it moves the whole dwell mean.

A table read by the operator (``second_reading_tolerance_arcsec`` > 0, the ``bacal-display/1``
dialect) is read twice per dwell. Its readings with a velocity are the operator's; those without
(NaN) repeat the last one. A dwell starts only at an operator reading, and when it is due it is
held (state ``waiting_for_reading``) until the next operator reading: one that differs from the
dwell's first by more than the tolerance rejects it (the table moved), and either way its φ is
the mean of the two. That second reading starts the next dwell at the same position: at once, or
after ``settle_s`` when it rejected the dwell. A data stream that ends first cuts the dwell off.

Data recorded while the face is 0 or unknown are never used; a face change aborts a dwell.
After a dwell, the next one at the same still position starts at once if the plan's next
position on this face is that angle (the time-symmetric schedule repeats its turning points; a
rejected dwell is retried); otherwise the table must move first.

The state machine and the dwell evaluation share the open dwell's bookkeeping, which is why
they stay in one module of slightly over 500 lines.
"""

from dataclasses import dataclass, field
import heapq
import math
from typing import Any, Union

import numpy as np
from scipy.stats import chi2

from bacal_core.model import Stand
from bacal_core.run.dwell import Dwell, RunData
from bacal_core.run.plan import angle_difference, FACES, Plan, PlanProgress
from bacal_core.run.records import DwellRecord
from bacal_core.run.settings import RunSettings
from bacal_core.run.status import RunStatus
from bacal_core.units import ARCSEC as ARCSEC_RAD

NS = 1_000_000_000

FACE_RANK, ANGLE_RANK, ACCEL_RANK = 0, 1, 2
STREAM_NAMES = {FACE_RANK: 'face', ANGLE_RANK: 'angle', ACCEL_RANK: 'accel'}


def seconds_to_ns(value: float) -> int:
    """Return ``value`` seconds as integer nanoseconds."""
    return int(round(value * NS))


def _covered_ns(windows: list[tuple[int, int, Any, Any]]) -> int:
    """Return the time [ns] the ``(start, end, y, cov)`` windows cover, gaps left out."""
    steps = np.array([end - start for start, end, _, _ in windows], dtype=np.int64)
    typical = int(np.median(steps))
    return int(np.where(steps > 2 * typical, typical, steps).sum())


@dataclass(frozen=True)
class DwellClosed:
    """Event: a candidate dwell was accepted or rejected."""

    record: DwellRecord


@dataclass(frozen=True)
class FaceChanged:
    """Event: the face in effect changed at ``t`` [s]."""

    t: float
    face: int
    previous: int


@dataclass(frozen=True)
class PlanComplete:
    """Event: every planned position on both faces has an accepted dwell: estimate now."""

    t: float
    n_dwells: int


@dataclass(frozen=True)
class InputRejected:
    """Event: one input message was not used; ``reason`` names the field and value."""

    stream: str
    reason: str


Event = Union[DwellClosed, FaceChanged, PlanComplete, InputRejected]


@dataclass
class _Segment:
    """A still run of table readings and its averaging interval (integer ns)."""

    anchor: float
    t_a: int
    t_b: int
    face: int
    angles: list[tuple[int, float]] = field(default_factory=list)
    windows: list[tuple[int, int, np.ndarray, np.ndarray]] = field(default_factory=list)
    last_angle_ns: int | None = None
    max_gap_ns: int = 0
    held: bool = False


class RunLogic:
    """
    Turn the three input streams into dwells, plan progress and the trigger to estimate.

    Parameters
    ----------
    settings : RunSettings
        Detection and acceptance settings.
    plan : Plan
        Planned positions.
    """

    def __init__(self, settings: RunSettings, plan: Plan) -> None:
        self.settings = settings
        self.plan = plan
        self.progress = PlanProgress(plan, math.radians(settings.plan_tolerance_deg))
        self._tol = settings.still_tolerance_arcsec * ARCSEC_RAD
        self._vel_tol = settings.still_velocity_arcsec_s * ARCSEC_RAD
        self._settle = seconds_to_ns(settings.settle_s)
        self._dwell = seconds_to_ns(settings.dwell_s)
        self._horizon = seconds_to_ns(settings.reorder_horizon_s)
        self._max_gap = seconds_to_ns(max(settings.max_angle_gap_s,
                                          (1.0 - settings.min_coverage) * settings.dwell_s))
        self._second = settings.second_reading_tolerance_arcsec * ARCSEC_RAD
        self._lo_hi_cache: dict[int, tuple[float, float]] = {}
        self._queue: list[tuple[int, int, int, Any]] = []
        self._seq = 0
        self._latest: dict[int, int | None] = {ANGLE_RANK: None, ACCEL_RANK: None}
        self.processed_ns: int | None = None
        self.face = 0
        self.received_face = 0
        self.last_phi = math.nan
        self._last_accel_ns: int | None = None
        self.counters: dict[str, int] = {}
        self._clear_run()

    # ---------------------------------------------------------------- public input API

    def add_angle(self, stamp_ns: int, phi: float, velocity: float = math.nan) -> list[Event]:
        """Add a table reading φ [rad] (φ̇ [rad/s], NaN when the table gives none)."""
        if not math.isfinite(phi):
            return self.reject_input('angle', f'table reading phi={phi!r} is not finite')
        if math.isinf(velocity):
            return self.reject_input('angle', f'table velocity={velocity!r} is not finite')
        return self._push(stamp_ns, ANGLE_RANK, (float(phi), float(velocity)))

    def add_accel(self, stamp_ns: int, y: Any, cov: Any) -> list[Event]:
        """Add a window mean y [(3,) m/s²] with the covariance of that mean [(3, 3) (m/s²)²]."""
        y_arr = np.asarray(y, dtype=float)
        cov_arr = np.asarray(cov, dtype=float)
        if y_arr.shape != (3,) or not np.all(np.isfinite(y_arr)):
            return self.reject_input('accel', f'window mean y={y_arr.tolist()} is not 3 finite '
                                     'values')
        if cov_arr.shape == (9,):
            cov_arr = cov_arr.reshape(3, 3)
        if cov_arr.shape != (3, 3) or not np.all(np.isfinite(cov_arr)):
            return self.reject_input('accel', f'window covariance {cov_arr.tolist()} is not a '
                                     'finite 3x3 matrix')
        if np.any(np.diag(cov_arr) <= 0.0):
            return self.reject_input('accel', 'window covariance diagonal '
                                     f'{np.diag(cov_arr).tolist()} is not > 0 (no covariance '
                                     'reported?)')
        return self._push(stamp_ns, ACCEL_RANK, (y_arr, cov_arr))

    def add_face(self, stamp_ns: int, face: int) -> list[Event]:
        """Add a face change: 1 or 2 mounted and ready, 0 not mounted."""
        if face not in (0, *FACES):
            return self.reject_input('face', f'face={face!r} is not 0, 1 or 2')
        self.received_face = face
        if self.processed_ns is not None and stamp_ns < self.processed_ns:
            self._count('late face changes applied at the release time')
            stamp_ns = self.processed_ns
        return self._push(stamp_ns, FACE_RANK, face)

    def reject_input(self, stream: str, reason: str) -> list[Event]:
        """Count an input of ``stream`` that cannot be used; ``reason`` names field and value."""
        self._count(f'rejected {stream} inputs')
        return [InputRejected(stream, reason)]

    def flush(self) -> list[Event]:
        """Process every buffered event (end of a recording)."""
        return self._release(None)

    def reset(self) -> None:
        """Forget the dwells and the progress of this run; the mounted face stays."""
        self._clear_run()

    def restore(self, records: list[DwellRecord]) -> None:
        """Take back the dwell records an earlier process of this run made (a restart).

        The plan progress follows the accepted ones; the next record is numbered after them.
        A plan already complete raises no second `PlanComplete`.
        """
        self._clear_run()
        self.records.extend(records)
        for record in self.records:
            if record.accepted and record.plan_index is not None:
                self.progress.mark(record.plan_index)
        self._completed = self.progress.complete

    # ---------------------------------------------------------------- results

    @property
    def accepted(self) -> list[DwellRecord]:
        """Return the accepted dwell records in the order they were made."""
        return [r for r in self.records if r.accepted]

    def dwells(self) -> list[Dwell]:
        """Return the accepted dwells as estimator `Dwell` objects."""
        return [r.to_dwell() for r in self.accepted]

    def run_data(self, stand: Stand, metadata: dict[str, Any]) -> RunData:
        """Return the accepted dwells with the stand inputs as `RunData`."""
        return RunData(dwells=self.dwells(), stand=stand, metadata=metadata)

    def state(self) -> str:
        """Return the state name for the operator."""
        if self._latest[ANGLE_RANK] is None or self._latest[ACCEL_RANK] is None:
            return 'waiting_for_data'
        if self.progress.complete:
            return 'complete'
        if self.face not in FACES:
            return 'no_face'
        seg = self._segment
        if seg is None:
            return 'waiting_for_move' if self._await_move else 'moving'
        if seg.held:
            return 'waiting_for_reading'
        if self.processed_ns is None or self.processed_ns < seg.t_a:
            return 'settling'
        return 'averaging'

    def status(self) -> RunStatus:
        """Return the run status and progress (the ``/bacal/run/status`` message)."""
        nxt = self.next_angle()
        seg = self._segment
        countdown = None
        if seg is not None and self.processed_ns is not None:
            end = seg.t_a if self.processed_ns < seg.t_a else seg.t_b
            countdown = max(0.0, (end - self.processed_ns) / NS)
        remaining = len(self.plan.positions) - sum(self.progress.done)
        per_pos = self.settings.settle_s + self.settings.dwell_s
        eta = None
        if remaining:
            eta = (countdown or 0.0) + (remaining - (1 if seg is not None else 0)) * per_pos
        last = self.records[-1] if self.records else None
        return RunStatus(
            state=self.state(),
            time=None if self.processed_ns is None else self.processed_ns / NS,
            face=self.face,
            face_request=self.progress.face_request(self.face),
            plan=self.plan.name,
            done={f: self.progress.done_count(f) for f in FACES},
            total={f: self.plan.count(f) for f in FACES},
            current_angle_deg=(math.degrees(self.last_phi) if math.isfinite(self.last_phi)
                               else None),
            next_angle_deg=None if math.isnan(nxt) else math.degrees(nxt),
            dwell_countdown_s=countdown,
            eta_s=eta,
            accepted=len(self.accepted),
            rejected=len(self.records) - len(self.accepted),
            last_dwell=None if last is None else {'index': last.index, 'face': last.face,
                                                  'accepted': last.accepted,
                                                  'reason': last.reason},
            warnings=dict(self.counters))

    def next_angle(self) -> float:
        """Return the angle [rad] to go to next on the mounted face, NaN when none."""
        if self.face not in FACES:
            return math.nan
        pos = self.progress.next_position(self.face)
        return math.nan if pos is None else pos.phi

    # ---------------------------------------------------------------- internals

    def _clear_run(self) -> None:
        self.records: list[DwellRecord] = []
        self.progress.reset()
        self._segment: _Segment | None = None
        self._await_move = False
        self._await_anchor = math.nan
        self._completed = False

    def _count(self, what: str) -> None:
        self.counters[what] = self.counters.get(what, 0) + 1

    def _push(self, stamp_ns: int, rank: int, payload: Any) -> list[Event]:
        if rank != FACE_RANK and self.processed_ns is not None and stamp_ns < self.processed_ns:
            return self.reject_input(
                STREAM_NAMES[rank], f'{STREAM_NAMES[rank]} stamp {stamp_ns / NS:.9f} s is older '
                f'than the processed time {self.processed_ns / NS:.9f} s (late beyond the reorder '
                'horizon)')
        if rank in self._latest:
            latest = self._latest[rank]
            self._latest[rank] = stamp_ns if latest is None else max(latest, stamp_ns)
        heapq.heappush(self._queue, (stamp_ns, rank, self._seq, payload))
        self._seq += 1
        angle, accel = self._latest[ANGLE_RANK], self._latest[ACCEL_RANK]
        if angle is None or accel is None:
            return []
        return self._release(min(angle, accel) - self._horizon)

    def _release(self, watermark: int | None) -> list[Event]:
        events: list[Event] = []
        while self._queue and (watermark is None or self._queue[0][0] <= watermark):
            stamp, rank, _, payload = heapq.heappop(self._queue)
            self.processed_ns = stamp
            observed = self._second and rank == ANGLE_RANK and not math.isnan(payload[1])
            self._close_if_due(stamp, events, payload[0] if observed else None)
            if rank == FACE_RANK:
                self._on_face(stamp, payload, events)
            elif rank == ANGLE_RANK:
                self._on_angle(stamp, payload[0], payload[1], events)
            else:
                self._on_accel(stamp, payload[0], payload[1])
        if watermark is None and self._segment is not None:
            self._close_if_due(None, events)
        return events

    def _on_face(self, stamp: int, face: int, events: list[Event]) -> None:
        if face == self.face:
            return
        seg = self._segment
        if seg is not None and stamp >= seg.t_a:
            self._emit(seg, events, f'face changed from {self.face} to {face} during the dwell')
        events.append(FaceChanged(stamp / NS, face, self.face))
        self.face = face
        self._segment = None
        self._await_move = False

    def _still(self, velocity: float) -> bool:
        return math.isnan(velocity) or abs(velocity) <= self._vel_tol

    def _starts(self, velocity: float) -> bool:
        """Whether a still reading may start a dwell: any, or an operator's (read by one)."""
        return self._still(velocity) and not (self._second and math.isnan(velocity))

    def _on_angle(self, stamp: int, phi: float, velocity: float, events: list[Event]) -> None:
        self.last_phi = phi
        if self.face not in FACES:
            return
        seg = self._segment
        if seg is None:
            if self._await_move:
                if abs(angle_difference(phi, self._await_anchor)) <= self._tol and \
                        self._still(velocity):
                    return
                self._await_move = False
            if self._starts(velocity):
                self._start(stamp, phi)
            return
        off = angle_difference(phi, seg.anchor)
        if abs(off) > self._tol or not self._still(velocity):
            if stamp >= seg.t_a:
                what = (f'velocity {velocity / ARCSEC_RAD:.1f} arcsec/s'
                        if abs(off) <= self._tol else
                        f'reading {math.degrees(phi):.6f} deg is {off / ARCSEC_RAD:+.1f} arcsec '
                        'from the dwell angle')
                self._emit(seg, events, f'table moved at t={stamp / NS:.3f} s: {what} '
                           f'(tolerance {self.settings.still_tolerance_arcsec:g} arcsec, '
                           f'{self.settings.still_velocity_arcsec_s:g} arcsec/s)')
            self._segment = None
            if self._starts(velocity):
                self._start(stamp, phi)
            return
        if seg.t_a <= stamp <= seg.t_b:
            if seg.last_angle_ns is not None:
                seg.max_gap_ns = max(seg.max_gap_ns, stamp - seg.last_angle_ns)
            seg.angles.append((stamp, phi))
        if stamp <= seg.t_b:
            seg.last_angle_ns = stamp

    def _on_accel(self, stamp: int, y: np.ndarray, cov: np.ndarray) -> None:
        previous = self._last_accel_ns
        self._last_accel_ns = stamp
        seg = self._segment
        if seg is None or previous is None:
            return
        if previous >= seg.t_a and stamp <= seg.t_b:
            seg.windows.append((previous, stamp, y, cov))

    def _start(self, stamp: int, phi: float) -> None:
        t_a = stamp + self._settle
        self._segment = _Segment(anchor=phi, t_a=t_a, t_b=t_a + self._dwell, face=self.face,
                                 last_angle_ns=stamp)

    def _close_if_due(self, stamp: int | None, events: list[Event],
                      reading: float | None = None) -> None:
        seg = self._segment
        if seg is None:
            return
        if stamp is None:
            if self.processed_ns is None or self.processed_ns < seg.t_b or self._second:
                self._count('dwells cut off by the end of the data')
                self._segment = None
                return
        elif stamp <= seg.t_b:
            return
        elif self._second and reading is None:
            seg.held = True
            return
        record = self._evaluate(seg, reading)
        events.append(DwellClosed(record))
        self.records.append(record)
        if record.accepted and record.plan_index is not None:
            self.progress.mark(record.plan_index)
        nxt = self.progress.next_position(seg.face)
        anchor, t_a, last = seg.anchor, seg.t_b, seg.last_angle_ns
        if reading is not None and stamp is not None:
            moved = abs(angle_difference(reading, seg.anchor)) > self._second
            anchor, t_a, last = reading, stamp + (self._settle if moved else 0), stamp
        if nxt is not None and \
                abs(angle_difference(nxt.phi, anchor)) <= self.progress.tolerance_rad:
            self._segment = _Segment(anchor=anchor, t_a=t_a, t_b=t_a + self._dwell,
                                     face=seg.face, last_angle_ns=last)
        else:
            self._segment = None
            self._await_move = True
            self._await_anchor = anchor
        if self.progress.complete and not self._completed:
            self._completed = True
            events.append(PlanComplete(seg.t_b / NS, len(self.accepted)))

    def _emit(self, seg: _Segment, events: list[Event], reason: str) -> None:
        record = self._rejected(seg, reason)
        self.records.append(record)
        events.append(DwellClosed(record))

    def _rejected(self, seg: _Segment, reason: str, **kw: Any) -> DwellRecord:
        self._count('rejected dwells')
        values: dict[str, Any] = {
            'index': len(self.records), 'face': seg.face, 'accepted': False, 'reason': reason,
            't_start': seg.t_a / NS, 't_end': seg.t_b / NS, 'phi': math.nan,
            'phi_std': math.nan, 'y': None, 'cov': None, 'n_windows': len(seg.windows),
            'n_angles': len(seg.angles), 'variance_ratio': (), 'plan_index': None}
        values.update(kw)
        return DwellRecord(**values)

    def _bounds(self, n: int) -> tuple[float, float]:
        if n not in self._lo_hi_cache:
            a = self.settings.variance_alpha
            self._lo_hi_cache[n] = (float(chi2.ppf(a / 2.0, n - 1)) / (n - 1),
                                    float(chi2.ppf(1.0 - a / 2.0, n - 1)) / (n - 1))
        return self._lo_hi_cache[n]

    def _evaluate(self, seg: _Segment, second: float | None = None) -> DwellRecord:
        s = self.settings
        n = len(seg.windows)
        if second is not None:
            off = angle_difference(second, seg.anchor)
            if abs(off) > self._second:
                self._count('dwells rejected on the second reading')
                return self._rejected(seg, f'second reading {math.degrees(second):.6f} deg '
                                      f'differs by {off / ARCSEC_RAD:+.1f} arcsec from the first '
                                      f'> second_reading_tolerance_arcsec '
                                      f'{s.second_reading_tolerance_arcsec:g}')
        if n < s.min_windows:
            return self._rejected(seg, f'too few accelerometer windows: {n} < min_windows '
                                  f'{s.min_windows}')
        w0, w1 = seg.windows[0][0], seg.windows[-1][1]
        covered = _covered_ns(seg.windows) / self._dwell
        if covered < s.min_coverage:
            return self._rejected(seg, f'accelerometer windows cover {covered:.1%} of the dwell '
                                  f'< min_coverage {s.min_coverage:.0%}')
        gap = max(seg.max_gap_ns, seg.t_b - (seg.last_angle_ns or seg.t_a))
        if gap > self._max_gap:
            return self._rejected(seg, f'table readings missing for {gap / NS:.3f} s > '
                                  f'{self._max_gap / NS:g} s (the longer of max_angle_gap_s '
                                  f'{s.max_angle_gap_s:g} and (1 - min_coverage) * dwell_s)')
        phis = np.array([phi for t, phi in seg.angles if w0 <= t <= w1])
        if phis.size == 0:
            return self._rejected(seg, 'no table reading inside the averaged windows')
        ys = np.array([w[2] for w in seg.windows])
        covs = np.array([w[3] for w in seg.windows])
        y = ys.mean(axis=0)
        reported = covs.mean(axis=0)
        scatter = np.cov(ys, rowvar=False, ddof=1)
        ratio = np.diag(scatter) / np.diag(reported)
        lo, hi = self._bounds(n)
        if second is not None:
            phis = np.array([seg.anchor, seg.anchor + angle_difference(second, seg.anchor)])
        phi = float(phis.mean())
        phi_std = float(phis.std(ddof=1)) if phis.size > 1 else 0.0
        ratios = tuple(float(r) for r in ratio)
        span: dict[str, Any] = {'t_start': w0 / NS, 't_end': w1 / NS, 'phi': phi,
                                'phi_std': phi_std, 'n_angles': int(phis.size),
                                'variance_ratio': ratios}
        for axis, r in zip('xyz', ratios):
            if not lo <= r <= hi:
                return self._rejected(seg, f'window variance out of family: channel {axis} '
                                      f'scatter/reported = {r:.3f} outside [{lo:.3f}, {hi:.3f}] '
                                      f'(n={n} windows)', **span)
        scale = np.sqrt(ratio)
        cov = reported / n * np.outer(scale, scale)
        plan_index = self.progress.match(seg.face, phi)
        return DwellRecord(index=len(self.records), face=seg.face, accepted=True, reason='',
                           y=y, cov=cov, n_windows=n, plan_index=plan_index, **span)
