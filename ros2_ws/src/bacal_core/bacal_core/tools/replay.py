"""Re-estimate a recorded run: ``./bacal replay BAG --params-file STAND.yaml --output CAL.yaml``.

The recording (any rosbag2 recording: MCAP or sqlite3 storage, split or not, with or without
metadata.yaml, or a bare ``.mcap``/``.db3`` file, read with ``bacal_core.recording.reader``) goes
through the same run logic and the same method as the live estimator node. Parameters, lowest
precedence first: the stand parameter file stored in the recording's metadata, the parameters the
live estimator published on ``/bacal/estimator/run_inputs`` (they include ``level_arcsec`` set
during the run), ``--params-file``, then the model-option flags (``--drift``, ``--chi fixed``,
``--initializer polar``, ...).

The block frame (``frame_id``: the ``header.frame_id`` every accelerometer window must carry) is
the one these parameters give, else the frame id of the recording's first Imu message (a
recording made by another tool may use any), or ``--frame-id NAME``. A window in another frame is
a rejected input, as live: counted, and each kind of rejection is one stderr line naming the
values; the calibration's provenance says which frame was used and where it came from.

What the live node decided on that is not in a stamped message is taken from ``run_inputs`` when
the recording has it: the time each face change took effect, the first table and accelerometer
message it received (earlier recorded ones are skipped) and the dwells the last live estimate
used (when the run settings are unchanged), so the replay of a live run reproduces its
calibration bit for bit; ``--all-dwells`` uses every recorded message and accepted dwell.
Without ``run_inputs`` (another recorder, no estimator running) the face changes take effect at
their log time and the dwells are those at plan completion (else all).

Exit status 0 only for an accepted calibration (`pipeline.Verdict`: plan complete, converged,
physically plausible, every check passed). A calibration written but not accepted exits with
5 (`session.NOT_ACCEPTED_EXIT`) after one stderr line naming the reasons. Errors print one line
on stderr and exit non-zero: 2 for bad arguments or parameters, 3 for an unreadable recording,
4 for a recording the method cannot estimate from.

Pure module: no rclpy.
"""

import argparse
from dataclasses import dataclass, field, replace
from pathlib import Path
import sys
from typing import Any, Iterable, Iterator, Optional, Sequence

import numpy as np
import yaml

from bacal_core.recording.errors import BagError
from bacal_core.recording.reader import Bag
from bacal_core.run import topics
from bacal_core.run.config import group_names, load_parameter_file, StandConfig, StandConfigError
from bacal_core.run.inputs import add_imu, add_joint_state, stamp_to_ns
from bacal_core.run.logic import InputRejected, PlanComplete, RunLogic
from bacal_core.run.plan import FACES
from bacal_core.run.records import DwellRecord, format_dwell_records, RecordError, RunInput
from bacal_core.run.session import (calibrate_run, CalibratedRun, NOT_ACCEPTED_EXIT,
                                    not_accepted_line)
from bacal_core.tools.cli import ArgumentParser, finite_float


class ReplayError(Exception):
    """A replay that cannot go on; ``exit_code`` says which kind (see the module text)."""

    def __init__(self, message: str, exit_code: int) -> None:
        super().__init__(message)
        self.exit_code = exit_code


@dataclass
class Recording:
    """What a recording holds for the estimator besides the data streams (log-time order)."""

    path: Path
    face_messages: list[tuple[int, int]] = field(default_factory=list)
    run_inputs: list[RunInput] = field(default_factory=list)
    stored_parameters: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    #: The live estimator's dwell records by index (a restarted recorder hears them again).
    live_records: dict[int, DwellRecord] = field(default_factory=dict)
    #: Indices recorded with two different records (a reset or an estimator started afresh).
    live_conflicts: set[int] = field(default_factory=set)
    #: ``custom_data.recorder_restarts`` of the recording (0 when absent).
    recorder_restarts: int = 0


def read_recording(path: Path) -> Recording:
    """
    Read the face, run inputs and stored parameters of a recording (``Bag`` accepts any).

    Raises
    ------
    ReplayError
        (exit code 3) naming the path and the problem.
    """
    rec = Recording(path)
    try:
        with Bag(path) as bag:
            stored = bag.metadata.get('stand_parameters')
            if stored:
                try:
                    rec.stored_parameters = load_parameter_file(stored)
                except StandConfigError as exc:
                    rec.warnings.append(f'stand parameters stored in the recording ignored: '
                                        f'{exc}')
            restarts = bag.metadata.get('recorder_restarts', '0') or '0'
            rec.recorder_restarts = int(restarts) if restarts.isdigit() else 0
            for topic, log_time, msg in bag.messages((topics.FACE, topics.RUN_INPUTS,
                                                      topics.DWELLS)):
                if topic == topics.FACE:
                    rec.face_messages.append((log_time, int(msg.data)))
                elif topic == topics.DWELLS:
                    _add_live_record(rec, log_time, msg.data)
                else:
                    rec.run_inputs.append(_run_input(path, log_time, msg.data))
            rec.warnings += list(bag.warnings)
    except BagError as exc:
        raise ReplayError(str(exc), 3) from None
    return rec


def data_messages(rec: Recording) -> Iterator[tuple[str, int, Any]]:
    """Stream the table and accelerometer messages (second pass, no copy); warnings to ``rec``."""
    try:
        with Bag(rec.path) as bag:
            yield from bag.messages((topics.ANGLE, topics.SPECIFIC_FORCE))
            rec.warnings += [w for w in bag.warnings if w not in rec.warnings]
    except BagError as exc:
        raise ReplayError(str(exc), 3) from None


def _add_live_record(rec: Recording, log_time: int, text: str) -> None:
    """Keep a recorded live dwell record; a repeat of the same record is harmless."""
    try:
        record = DwellRecord.from_dict(yaml.safe_load(text))
    except (RecordError, yaml.YAMLError, TypeError, ValueError) as exc:
        raise ReplayError(f'{rec.path}: {topics.DWELLS} message at log time {log_time} ns is '
                          f'not a dwell record: {exc}', 3) from None
    known = rec.live_records.get(record.index)
    if known is not None and known.to_dict() != record.to_dict():
        rec.live_conflicts.add(record.index)
    rec.live_records[record.index] = record


def _run_input(path: Path, log_time: int, text: str) -> RunInput:
    try:
        return RunInput.parse(text)
    except RecordError:
        raise ReplayError(f'{path}: {topics.RUN_INPUTS} message at log time {log_time} ns is '
                          f'not a run-input entry: {text[:80]!r}', 3) from None


def first_frame_id(path: Path) -> Optional[str]:
    """Return the ``header.frame_id`` of the first recorded Imu window, None without one."""
    try:
        with Bag(path) as bag:
            for _, _, msg in bag.messages((topics.SPECIFIC_FORCE,)):
                return str(msg.header.frame_id)
    except BagError as exc:
        raise ReplayError(str(exc), 3) from None
    return None


def replay_parameters(rec: Recording, params_file: Optional[Path],
                      flags: dict[str, Any]) -> tuple[dict[str, Any], str]:
    """
    Merge stored, live, file and flag parameters (later wins); say where ``frame_id`` came from.

    Returns
    -------
    values : dict
        The merged parameters, unchecked; ``frame_id`` is the first Imu window's when none of
        them gives it (the default when the recording has no Imu message).
    frame_id_from : str
        Which of them gave ``frame_id``.
    """
    live = [e for e in rec.run_inputs if e.kind == 'parameters']
    layers = [('the stand parameters stored in the recording', rec.stored_parameters),
              ('the parameters the live estimator published',
               (live[-1].parameters or {}) if live else {}),
              (str(params_file), {} if params_file is None else load_parameter_file(params_file)),
              ('--frame-id', flags)]
    values: dict[str, Any] = {}
    frame_from = ''
    for origin, layer in layers:
        values.update(layer)
        if 'frame_id' in layer:
            frame_from = origin
    if not values:
        raise StandConfigError('the recording holds no stand parameters; give --params-file')
    if not frame_from:
        first = first_frame_id(rec.path)
        if first is None:
            frame_from = 'the default (no Imu message in the recording)'
        else:
            values['frame_id'], frame_from = first, 'the first Imu message of the recording'
    return values, frame_from


def effective_config(rec: Recording, params_file: Optional[Path],
                     flags: dict[str, Any]) -> StandConfig:
    """Merge stored, live, file and flag parameters (`replay_parameters`) and check them."""
    return StandConfig.from_values(replay_parameters(rec, params_file, flags)[0])


def face_events(rec: Recording,
                entries: Optional[Sequence[RunInput]] = None) -> list[tuple[int, int]]:
    """Return (time ns, face) of the face changes: as the live node applied them, else logged."""
    entries = rec.run_inputs if entries is None else entries
    live = [(e.stamp_ns, e.face) for e in entries if e.kind == 'face' and e.face is not None]
    return live if live else list(rec.face_messages)


def live_dwell_selection(rec: Recording, config: StandConfig) -> Optional[list[int]]:
    """Return the dwell indices of the last live estimate, None when they do not apply."""
    if any(e.kind == 'reset' for e in rec.run_inputs):
        return None
    estimates = [e for e in rec.run_inputs if e.kind == 'estimate']
    live = [e for e in rec.run_inputs if e.kind == 'parameters']
    if not estimates or not live:
        return None
    given = dict(live[-1].parameters or {})
    # a live estimator that published no frame_id checked no frame: any is the one it used
    given.setdefault('frame_id', config['frame_id'])
    try:
        live_config = StandConfig.from_values(given)
    except StandConfigError:
        return None
    if any(live_config[n] != config[n] for n in group_names('run')):
        return None
    return list(estimates[-1].dwells or ())


class Rejections:
    """The rejected inputs of a replay: a count per (stream, reason), the first `KINDS` kept.

    Reasons name the values, so a stream of bad values would make as many kinds as inputs; past
    `KINDS` they are counted per stream only.
    """

    #: Distinct (stream, reason) pairs kept.
    KINDS = 10

    def __init__(self) -> None:
        self.kinds: dict[tuple[str, str], int] = {}
        self.others: dict[str, int] = {}

    def add(self, stream: str, reason: str, n: int = 1) -> None:
        """Count ``n`` rejected inputs of ``stream`` for ``reason``."""
        key = (stream, reason)
        if key in self.kinds or len(self.kinds) < self.KINDS:
            self.kinds[key] = self.kinds.get(key, 0) + n
        else:
            self.others[stream] = self.others.get(stream, 0) + n

    def merge(self, other: 'Rejections') -> None:
        """Add the counts of ``other``."""
        for (stream, reason), n in other.kinds.items():
            self.add(stream, reason, n)
        for stream, n in other.others.items():
            self.others[stream] = self.others.get(stream, 0) + n

    @property
    def total(self) -> int:
        """Return the number of rejected inputs, of every kind."""
        return sum(self.kinds.values()) + sum(self.others.values())

    def lines(self) -> list[str]:
        """Return one line per kind (``'12 accel input(s) rejected: <reason>'``)."""
        out = [f'{n} {stream} input(s) rejected: {reason}'
               for (stream, reason), n in self.kinds.items()]
        out += [f'{n} more {stream} input(s) rejected for other reasons'
                for stream, n in self.others.items()]
        return out


@dataclass
class ReplayRun:
    """The run logic's outcome on a recording.

    ``notes`` are the stderr lines of the dwells taken from their live record (a recorder gap)
    and ``live_records_used`` their provenance entries; ``rejections`` counts the rejected
    inputs by stream and reason (`Rejections`).
    """

    records: list[DwellRecord]
    selected: list[DwellRecord]
    selection: str
    rejected_inputs: int
    notes: list[str] = field(default_factory=list)
    live_records_used: list[dict[str, Any]] = field(default_factory=list)
    rejections: Rejections = field(default_factory=Rejections)


def first_stamps(rec: Recording,
                 entries: Optional[Sequence[RunInput]] = None) -> dict[str, int]:
    """Return, per data topic, the stamp of the first message the live node received."""
    streams = {'angle': topics.ANGLE, 'accel': topics.SPECIFIC_FORCE}
    out: dict[str, int] = {}
    for e in rec.run_inputs if entries is None else entries:
        if e.kind == 'first_data' and e.stream in streams:
            topic = streams[e.stream]
            out[topic] = min(out.get(topic, e.stamp_ns), e.stamp_ns)
    return out


def estimator_processes(rec: Recording) -> list[list[RunInput]]:
    """Split the run inputs at each ``resume``: one list per process of the live estimator."""
    out: list[list[RunInput]] = [[]]
    for e in rec.run_inputs:
        if e.kind == 'resume':
            out.append([])
        out[-1].append(e)
    return out


@dataclass
class _Pass:
    """One pass of the run logic over the recorded data."""

    logic: RunLogic
    at_complete: Optional[list[DwellRecord]]
    stamps: dict[str, list[int]]
    rejections: Rejections = field(default_factory=Rejections)


def _run_pass(rec: Recording, config: StandConfig, faces: list[tuple[int, int]],
              first: dict[str, int], restored: Sequence[DwellRecord] = ()) -> _Pass:
    """Feed the recorded data (from the ``first`` stamps on) to a new run logic."""
    logic = RunLogic(config.run_settings(), config.plan())
    if restored:
        logic.restore(list(restored))
    for stamp, face in faces:
        logic.add_face(stamp, face)
    out = _Pass(logic, None, {topics.ANGLE: [], topics.SPECIFIC_FORCE: []})

    def consume(events: Iterable[Any]) -> None:
        for event in events:
            if isinstance(event, PlanComplete) and out.at_complete is None:
                out.at_complete = list(logic.accepted)
            elif isinstance(event, InputRejected):
                out.rejections.add(event.stream, event.reason)

    frame_id = config['frame_id']
    for topic, _, msg in data_messages(rec):
        stamp = stamp_to_ns(msg.header.stamp)
        out.stamps[topic].append(stamp)
        if topic in first and stamp < first[topic]:
            continue
        consume(add_joint_state(logic, msg) if topic == topics.ANGLE
                else add_imu(logic, msg, frame_id))
    if not any(out.stamps.values()):
        lost = ''.join(f'; {w}' for w in rec.warnings)
        raise ReplayError(f'{rec.path}: no {topics.ANGLE} or {topics.SPECIFIC_FORCE} messages in '
                          f'the recording{lost}', 4)
    consume(logic.flush())
    return out


def stream_gaps(stamps: dict[str, list[int]]) -> list[tuple[int, int]]:
    """Return the (last stamp before, first after) [ns] of each gap in the recorded streams.

    A gap is a step between consecutive stamps of a stream longer than twice its median step.
    """
    gaps: list[tuple[int, int]] = []
    for values in stamps.values():
        if len(values) < 3:
            continue
        ordered = np.sort(np.asarray(values, dtype=np.int64))
        steps = np.diff(ordered)
        typical = float(np.median(steps))
        for i in np.flatnonzero(steps > 2.0 * typical):
            gaps.append((int(ordered[i]), int(ordered[i + 1])))
    return sorted(gaps)


def _differs(remade: DwellRecord, live: DwellRecord) -> str:
    """Return how a re-made dwell differs from its live record ('' when it agrees)."""
    if remade.n_windows != live.n_windows or remade.n_angles != live.n_angles:
        return (f'{remade.n_windows} windows and {remade.n_angles} table readings, live '
                f'{live.n_windows} and {live.n_angles}')
    assert remade.y is not None and live.y is not None
    assert remade.cov is not None and live.cov is not None
    if not (np.allclose(remade.y, live.y, rtol=1e-12, atol=0.0)
            and np.allclose(remade.cov, live.cov, rtol=1e-12, atol=0.0)
            and abs(remade.phi - live.phi) <= 1e-12):
        return 'its mean output, covariance or angle differs'
    return ''


def _not_remade(index: int, why: str) -> ReplayError:
    return ReplayError(f'replay differs from the live run: dwell {index} used live is {why}; '
                       'rerun with --all-dwells', 4)


def reconcile(rec: Recording, config: StandConfig, chosen: Sequence[int],
              remade: Sequence[DwellRecord], final: Sequence[DwellRecord],
              gaps: Sequence[tuple[int, int]]) -> ReplayRun:
    """
    Choose the live estimate's dwells: re-made from the data, or live where a gap cut them.

    A dwell with a live record is found among the ``remade`` ones by face and averaged span
    and must agree with its record. One the recording cannot re-make (or re-makes from fewer
    data) is taken from its live record only when a gap of the recorded streams lies in its
    settling and averaging span, with a note; otherwise the replay differs from the live run
    (exit 4). Without a live record
    the dwell is the replay's own of that index (``final``).
    """
    by_span: dict[tuple[int, float, float], DwellRecord] = {}
    for r in remade:
        key = (r.face, r.t_start, r.t_end)
        if key not in by_span or (r.accepted and not by_span[key].accepted):
            by_span[key] = r
    by_index = {r.index: r for r in final}
    out = ReplayRun(list(final), [], 'the dwells of the last live estimate', 0)
    for i in chosen:
        live = rec.live_records.get(i)
        if live is None or not live.accepted:
            mine = by_index.get(i)
            if mine is None or not mine.accepted:
                raise _not_remade(i, 'not found' if mine is None
                                  else f'rejected: {mine.reason}')
            out.selected.append(mine)
            continue
        mine = by_span.get((live.face, live.t_start, live.t_end))
        diff = _differs(mine, live) if mine is not None and mine.accepted else ''
        if mine is not None and mine.accepted and not diff:
            out.selected.append(replace(mine, index=live.index, plan_index=live.plan_index))
            continue
        lo = int(round((live.t_start - config['settle_s']) * 1e9))
        hi = int(round(live.t_end * 1e9))
        cut = [g for g in gaps if g[0] < hi and g[1] > lo]
        if not cut:
            raise _not_remade(i, f're-made from the recording with {diff}' if diff else
                              'not found' if mine is None else f'rejected: {mine.reason}')
        t1, t2 = cut[0][0] / 1e9, cut[-1][1] / 1e9
        restarted = (f' (recorder restarted {rec.recorder_restarts}×)'
                     if rec.recorder_restarts else '')
        out.notes.append(f'dwell {i}: the recording has a gap{restarted} from {t1:.3f} to '
                         f'{t2:.3f} s; the live dwell record is used')
        out.live_records_used.append({'dwell': i, 'gap_s': [t1, t2],
                                      'recorder_restarts': rec.recorder_restarts})
        out.selected.append(live)
    if out.notes:
        used = {r.index: r for r in out.selected}
        out.records = [used.get(i, rec.live_records[i]) for i in sorted(rec.live_records)]
    return out


def run_logic_on(rec: Recording, config: StandConfig, all_dwells: bool = False) -> ReplayRun:
    """
    Feed the recording through the run logic and choose the dwells to estimate from.

    For the live selection each process of the live estimator is replayed as it ran: a
    restarted one (a ``resume`` run input) starts a new run logic, given back the dwell records
    it took from its journal (their live records, else the replay's), with its own face times
    and first data stamps.
    """
    chosen = None if all_dwells else live_dwell_selection(rec, config)
    if chosen is None:
        one = _run_pass(rec, config, face_events(rec), {} if all_dwells else first_stamps(rec))
        records, accepted = list(one.logic.records), one.logic.accepted
        if all_dwells:
            selected, selection = accepted, 'all accepted dwells (--all-dwells)'
        elif one.at_complete is not None:
            selected, selection = one.at_complete, 'the dwells at plan completion'
        else:
            selected, selection = accepted, 'all accepted dwells (plan not complete)'
        return ReplayRun(records, selected, selection, one.rejections.total,
                         rejections=one.rejections)
    live_ok = bool(rec.live_records) and not rec.live_conflicts
    restored: list[DwellRecord] = []
    remade: list[DwellRecord] = []
    final: list[DwellRecord] = []
    rejections = Rejections()
    stamps: dict[str, list[int]] = {}
    for n, entries in enumerate(estimator_processes(rec)):
        if n:
            restored = _restored(rec, entries[0], final, live_ok)
        done = _run_pass(rec, config, face_events(rec, entries), first_stamps(rec, entries),
                         restored)
        final = list(done.logic.records)
        remade += final[len(restored):]
        rejections.merge(done.rejections)
        stamps = done.stamps
    if not live_ok:
        rec_run = reconcile(Recording(rec.path), config, chosen, [], final, [])
    else:
        rec_run = reconcile(rec, config, chosen, remade, final, stream_gaps(stamps))
    rec_run.rejected_inputs = rejections.total
    rec_run.rejections = rejections
    return rec_run


def _restored(rec: Recording, resume: RunInput, earlier: Sequence[DwellRecord],
              live_ok: bool) -> list[DwellRecord]:
    """Return the records a resumed estimator took back: live records, else the replay's."""
    mine = {r.index: r for r in earlier}
    out = []
    for i in resume.dwells or ():
        record = rec.live_records.get(i) if live_ok else None
        record = record or mine.get(i)
        if record is None:
            raise ReplayError(f'{rec.path}: the live estimator resumed with dwell {i}, which '
                              'neither the recorded dwell records nor the replay hold', 4)
        out.append(record)
    return out


def check_faces(path: Path, run: ReplayRun, rec: Recording) -> None:
    """Refuse a run without accepted dwells on a face, naming the face and why."""
    for face in FACES:
        if any(r.face == face for r in run.selected):
            continue
        seen = {f for _, f in face_events(rec)}
        if face not in seen:
            why = f'face {face} was never set on {topics.FACE}'
        else:
            rejected = [r for r in run.records if r.face == face and not r.accepted]
            why = (f'{len(rejected)} dwell(s) on face {face}, all rejected (first: '
                   f'{rejected[0].reason})' if rejected else f'no dwell found on face {face}')
        raise ReplayError(f'{path}: recording is missing face {face}: {why}', 4)


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = ArgumentParser(
        prog='replay', description='Re-estimate a recorded calibration run (rosbag2 directory, '
        "MCAP or sqlite3, or a .mcap/.db3 file) with the live estimator's run logic and method.")
    parser.add_argument('bag', type=Path, help='rosbag2 directory, or a .mcap or .db3 file')
    parser.add_argument('--params-file', type=Path, metavar='STAND.yaml',
                        help='stand parameter file; overrides what the recording holds')
    parser.add_argument('--output', type=Path, metavar='CAL.yaml',
                        help='calibration file to write (default: print it on stdout)')
    parser.add_argument('--drift', action=argparse.BooleanOptionalAction, default=None,
                        help='estimate (or not) a per-channel linear drift')
    parser.add_argument('--chi', choices=('estimate', 'fixed'), default=None,
                        help="axis elevation chi: 'estimate' or 'fixed' at chi_arcsec")
    parser.add_argument('--chi-arcsec', type=finite_float, default=None, metavar='ARCSEC',
                        help='attested chi for --chi fixed, arcsec')
    parser.add_argument('--initializer', choices=('polar', 'nominal'), default=None,
                        help='starting point of the iteration')
    parser.add_argument('--kalman', choices=('information', 'filterpy'), default=None,
                        help='step (a) implementation')
    parser.add_argument('--frame-id', metavar='NAME', default=None,
                        help='block frame: the header.frame_id of the accelerometer windows '
                        "to use (default: the recording's frame_id parameter, else its first "
                        "window's); windows in another frame are rejected")
    parser.add_argument('--all-dwells', action='store_true',
                        help='use every accepted dwell, not those of the live estimate')
    parser.add_argument('--dwells', type=Path, metavar='DWELLS.yaml',
                        help='also write every dwell record (accepted and rejected) here')
    return parser.parse_args(argv)


def replay(args: argparse.Namespace) -> tuple[CalibratedRun, str]:
    """Run the replay; return the calibration (with its YAML) and a one-line summary."""
    flags: dict[str, Any] = {}
    if args.drift is not None:
        flags['drift'] = args.drift
    if args.chi is not None:
        flags['chi_mode'] = args.chi
    if args.chi_arcsec is not None:
        flags['chi_arcsec'] = args.chi_arcsec
    if args.initializer is not None:
        flags['initializer'] = args.initializer
    if args.kalman is not None:
        flags['kalman'] = args.kalman
    if args.frame_id is not None:
        flags['frame_id'] = args.frame_id
    if args.params_file is not None and not args.params_file.is_file():
        raise ReplayError(f'{args.params_file}: no such parameter file', 2)
    rec = read_recording(args.bag)
    try:
        values, frame_from = replay_parameters(rec, args.params_file, flags)
        config = StandConfig.from_values(values)
    except StandConfigError as exc:
        raise ReplayError(str(exc), 2) from None
    run = run_logic_on(rec, config, all_dwells=args.all_dwells)
    for line in run.rejections.lines():     # before a refusal, which they may explain
        print(f'replay: {line}', file=sys.stderr)
    if args.dwells is not None:
        args.dwells.write_text(format_dwell_records(run.records))
    check_faces(args.bag, run, rec)
    source = {'source': 'replay', 'recording': str(args.bag),
              'params_file': None if args.params_file is None else str(args.params_file),
              'dwell_selection': run.selection, 'frame_id_from': frame_from}
    extra: dict[str, Any] = {'recording_warnings': rec.warnings}
    if run.live_records_used:
        extra['live_dwell_records_used'] = run.live_records_used
    for note in run.notes:
        print(f'replay: {note}', file=sys.stderr)
    try:
        calibrated = calibrate_run(config, run.records, run.selected, source, extra=extra)
    except ValueError as exc:
        raise ReplayError(f'{args.bag}: cannot estimate from the recording: {exc}', 4) from None
    per_face = ', '.join(f'face {f}: {sum(1 for r in run.selected if r.face == f)}'
                         for f in FACES)
    summary = (f'replay: {len(run.selected)} dwells ({per_face}; {run.selection}), '
               f'{len(run.records) - len(run.selected)} other dwell record(s)')
    return calibrated, summary


def main(argv: Optional[list[str]] = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        calibrated, summary = replay(args)
    except ReplayError as exc:
        print(f'replay: {exc}', file=sys.stderr)
        return exc.exit_code
    if args.output is None:
        sys.stdout.write(calibrated.text)
    else:
        try:
            args.output.parent.mkdir(parents=True, exist_ok=True)
            args.output.write_text(calibrated.text)
        except OSError as exc:
            print(f'replay: cannot write {args.output}: {exc}', file=sys.stderr)
            return 2
        summary += f'; written to {args.output}'
    print(summary, file=sys.stderr)
    if not calibrated.accepted:
        print(f'replay: {not_accepted_line(calibrated.result.verdict.reasons)}', file=sys.stderr)
        return NOT_ACCEPTED_EXIT
    return 0


if __name__ == '__main__':
    sys.exit(main())
