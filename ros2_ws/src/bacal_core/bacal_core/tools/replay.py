"""Re-estimate a recorded run: ``./bacal replay BAG --params-file STAND.yaml --output CAL.yaml``.

The recording (any rosbag2 recording: MCAP or sqlite3 storage, split or not, with or without
metadata.yaml, or a bare ``.mcap``/``.db3`` file, read with ``bacal_core.recording.reader``) goes
through the same run logic and the same method as the live estimator node. Parameters, lowest
precedence first: the stand parameter file stored in the recording's metadata, the parameters the
live estimator published on ``/bacal/estimator/run_inputs`` (they include ``level_arcsec`` set
during the run), ``--params-file``, then the model-option flags (``--drift``, ``--chi fixed``,
``--initializer polar``, ...).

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
from dataclasses import dataclass, field
from pathlib import Path
import sys
from typing import Any, Iterable, Iterator, Optional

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
            for topic, log_time, msg in bag.messages((topics.FACE, topics.RUN_INPUTS)):
                if topic == topics.FACE:
                    rec.face_messages.append((log_time, int(msg.data)))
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


def _run_input(path: Path, log_time: int, text: str) -> RunInput:
    try:
        return RunInput.parse(text)
    except RecordError:
        raise ReplayError(f'{path}: {topics.RUN_INPUTS} message at log time {log_time} ns is '
                          f'not a run-input entry: {text[:80]!r}', 3) from None


def effective_config(rec: Recording, params_file: Optional[Path],
                     flags: dict[str, Any]) -> StandConfig:
    """Merge stored, live, file and flag parameters (later wins) and check them."""
    values = dict(rec.stored_parameters)
    live = [e for e in rec.run_inputs if e.kind == 'parameters']
    if live:
        values.update(live[-1].parameters or {})
    if params_file is not None:
        values.update(load_parameter_file(params_file))
    values.update(flags)
    if not values:
        raise StandConfigError('the recording holds no stand parameters; give --params-file')
    return StandConfig.from_values(values)


def face_events(rec: Recording) -> list[tuple[int, int]]:
    """Return (time ns, face) of the face changes: as the live node applied them, else logged."""
    live = [(e.stamp_ns, e.face) for e in rec.run_inputs
            if e.kind == 'face' and e.face is not None]
    return live if live else list(rec.face_messages)


def live_dwell_selection(rec: Recording, config: StandConfig) -> Optional[list[int]]:
    """Return the dwell indices of the last live estimate, None when they do not apply."""
    if any(e.kind == 'reset' for e in rec.run_inputs):
        return None
    estimates = [e for e in rec.run_inputs if e.kind == 'estimate']
    live = [e for e in rec.run_inputs if e.kind == 'parameters']
    if not estimates or not live:
        return None
    try:
        live_config = StandConfig.from_values(live[-1].parameters or {})
    except StandConfigError:
        return None
    if any(live_config[n] != config[n] for n in group_names('run')):
        return None
    return list(estimates[-1].dwells or ())


@dataclass
class ReplayRun:
    """The run logic's outcome on a recording."""

    records: list[DwellRecord]
    selected: list[DwellRecord]
    selection: str
    rejected_inputs: int


def first_stamps(rec: Recording) -> dict[str, int]:
    """Return, per data topic, the stamp of the first message the live node received."""
    streams = {'angle': topics.ANGLE, 'accel': topics.SPECIFIC_FORCE}
    out: dict[str, int] = {}
    for e in rec.run_inputs:
        if e.kind == 'first_data' and e.stream in streams:
            topic = streams[e.stream]
            out[topic] = min(out.get(topic, e.stamp_ns), e.stamp_ns)
    return out


def run_logic_on(rec: Recording, config: StandConfig, all_dwells: bool = False) -> ReplayRun:
    """Feed the recording through the run logic and choose the dwells to estimate from."""
    logic = RunLogic(config.run_settings(), config.plan())
    first = {} if all_dwells else first_stamps(rec)
    for stamp, face in face_events(rec):
        logic.add_face(stamp, face)
    at_complete: Optional[list[DwellRecord]] = None
    rejected = 0

    def consume(events: Iterable[Any]) -> None:
        nonlocal at_complete, rejected
        for event in events:
            if isinstance(event, PlanComplete) and at_complete is None:
                at_complete = list(logic.accepted)
            elif isinstance(event, InputRejected):
                rejected += 1

    count = 0
    for topic, _, msg in data_messages(rec):
        count += 1
        if topic in first and stamp_to_ns(msg.header.stamp) < first[topic]:
            continue
        consume(add_joint_state(logic, msg) if topic == topics.ANGLE else add_imu(logic, msg))
    if count == 0:
        lost = ''.join(f'; {w}' for w in rec.warnings)
        raise ReplayError(f'{rec.path}: no {topics.ANGLE} or {topics.SPECIFIC_FORCE} messages in '
                          f'the recording{lost}', 4)
    consume(logic.flush())
    records = list(logic.records)
    if all_dwells:
        return ReplayRun(records, logic.accepted, 'all accepted dwells (--all-dwells)', rejected)
    chosen = live_dwell_selection(rec, config)
    if chosen is not None:
        by_index = {r.index: r for r in records}
        for i in chosen:
            if i not in by_index or not by_index[i].accepted:
                why = 'not found' if i not in by_index else f'rejected: {by_index[i].reason}'
                raise ReplayError(f'replay differs from the live run: dwell {i} used live is '
                                  f'{why}; rerun with --all-dwells', 4)
        return ReplayRun(records, [by_index[i] for i in chosen],
                         'the dwells of the last live estimate', rejected)
    if at_complete is not None:
        return ReplayRun(records, at_complete, 'the dwells at plan completion', rejected)
    return ReplayRun(records, logic.accepted, 'all accepted dwells (plan not complete)',
                     rejected)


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
    if args.params_file is not None and not args.params_file.is_file():
        raise ReplayError(f'{args.params_file}: no such parameter file', 2)
    rec = read_recording(args.bag)
    try:
        config = effective_config(rec, args.params_file, flags)
    except StandConfigError as exc:
        raise ReplayError(str(exc), 2) from None
    run = run_logic_on(rec, config, all_dwells=args.all_dwells)
    if args.dwells is not None:
        args.dwells.write_text(format_dwell_records(run.records))
    check_faces(args.bag, run, rec)
    source = {'source': 'replay', 'recording': str(args.bag),
              'params_file': None if args.params_file is None else str(args.params_file),
              'dwell_selection': run.selection}
    try:
        calibrated = calibrate_run(config, run.records, run.selected, source,
                                   extra={'recording_warnings': rec.warnings})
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
