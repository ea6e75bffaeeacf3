"""Seeded mutation fuzzing of the device decoders and the file readers: typed errors only.

    ./bacal env -- nice -n 10 python bench/fuzz.py [--count N] [--seed S] [--target T ...]
                                                   [--jobs J]

Every target takes one generated input and either returns or raises an error of its module's
own hierarchy (the *typed* errors); any other exception is a crash, an input that takes longer
than ``HANG_S`` is a hang. The inputs are mutations of valid inputs, seeded (``random.Random``):
bit flips, byte changes, deletions, insertions (random and protocol bytes), duplications,
truncations, splices of two valid inputs, and random bytes. For the YAML readers the text is
mutated as bytes, and the parsed document as a structure (wrong types, missing and unknown
keys, huge and non-finite numbers, deep nesting, shared references that dump as YAML alias
bombs); half of the mutated calibration files are re-signed so the mutation reaches the checks
behind the checksum.

Targets: ``accel-stream`` (``FrameDecoder.feed``, input cut at random places; every byte must be
accounted for), ``accel-frame`` (``decode_frame``), ``scpi`` (``LineSplitter`` and every
``bacal-scpi/1`` reply and command parser on each line), ``display`` (``ReadingStream`` of
``bacal-display/1``), ``calfile-text`` (``read_calibration``), ``calfile-doc`` (its checks on a
parsed document, ``calibration_from_document``), ``stand-text`` (``load_parameter_file`` and
``StandConfig`` with everything it builds) and ``stand-doc`` (the same from a parsed document).
The ``-doc`` targets run the readers' own checks without PyYAML (its constructor is Python even
over libyaml's parser and takes about a millisecond per file); the ``-text`` targets include it.
``--jobs J`` splits each target's count into J shards run in parallel processes, shard k seeded
with ``S + SHARD_SEED_STEP * k`` (one shard: exactly the sequence of ``--seed S``).

``tests/test_fuzz.py`` runs every target for a CI-sized count; this script runs the long count
and writes bench/fuzz.md and bench/fuzz.json (count, time, inputs/s, errors by type, crashes,
hangs, the slowest input).
"""

import argparse
from concurrent.futures import ProcessPoolExecutor
import datetime
import json
from pathlib import Path
import random
import signal
import sys
import time
import traceback
from typing import Any, Callable, Iterator

import yaml

from bacal_accel.codec import Frame
from bacal_accel.codec import ProtocolError as AccelProtocolError
from bacal_accel.frame1 import decode_frame, encode_frame, FRAME_SIZE, FrameDecoder, SYNC
from bacal_core.files.calfile import (calibration_from_document, CalibrationFileError,
                                      checksum_of, format_calibration, read_calibration)
from bacal_core.geometry import exp_so3
from bacal_core.parameters import PARAMETER_NAMES
from bacal_core.run.config import (load_parameter_file, parameters_from_document, StandConfig,
                                   StandConfigError)
from bacal_turntable.codec import Identity, LineSplitter, Measurement, ReadingStream, Status
from bacal_turntable.codec import ProtocolError as TableProtocolError
from bacal_turntable.display import DisplayCodec, format_reading
from bacal_turntable.scpi import (format_ack, format_error, format_identity, format_measurement,
                                  format_status, MAX_LINE, parse_angle, parse_command,
                                  parse_system_error, ScpiCodec)

sys.path.append(str(Path(__file__).resolve().parent))  # benchlib, when imported by a test
import benchlib  # noqa: E402, I100

#: An input taking longer than this, s, is a hang.
HANG_S = 5.0
_DUMPER = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)


class Hang(Exception):
    """An input ran longer than `HANG_S`."""


# ------------------------------------------------------------------ seeds (valid inputs)

def accel_seeds() -> list[bytes]:
    """Return valid ``bacal-frame/1`` streams: runs of consecutive frames."""
    frames = [encode_frame(Frame(seq % 65536, 1000 * seq,
                                 (seq * 7919 - 50000, -3 * seq, 9_800_000 + seq), status, 21.5))
              for seq, status in zip(range(65530, 65542), [0, 0, 8, 0, 1, 0] * 2)]
    return [b''.join(frames[:n]) for n in (1, 2, 5, 12)] + [frames[3]]


def scpi_seeds() -> list[bytes]:
    """Return valid ``bacal-scpi/1`` reply and command lines."""
    lines = [format_measurement(Measurement(45.00123, -0.0001, Status(moving=True))),
             format_measurement(Measurement(-179.99, 0.0, Status(fault=True, remote=True))),
             format_identity(Identity('BACAL', 'VT-1', 'SN42', '1.2')), format_ack(),
             format_status(Status(motorised=True)), format_error(-222, 'Data out of range'),
             b'0,"No error"\n', b'12.5\n', b'MEAS?\n', b'MOVE 45.5\n', b'*IDN?\n', b'STAT?\n']
    return [b''.join(lines)] + lines


def display_seeds() -> list[bytes]:
    """Return valid ``bacal-display/1`` reading lines."""
    lines = [format_reading(a) for a in (0.0, 45.0034, -44.99889, 179.999, -180.0)]
    lines += [b'45.0034\n', b'-44,99889\n', '-44\u00b059\'47.6"\n'.encode(), b'45 00 12.4\n']
    return [b''.join(lines)] + lines


def calibration_seeds() -> list[str]:
    """Return valid calibration files: the required sections, with and without others."""
    rng = random.Random(3)
    params = {n: (rng.uniform(-300, 300), rng.uniform(0.1, 2.0)) for n in PARAMETER_NAMES}
    C = exp_so3([1e-4, -2e-4, 0.3])
    accepted = {'status': 'accepted', 'reasons': []}
    return [format_calibration(params, C, {'acceptance': accepted}),
            format_calibration(params, C, {'acceptance': {'status': 'not_accepted',
                                                          'reasons': ['chi2: 812 > 760']},
                                           'stand': {'gamma_deg': 45.0,
                                                     'level_arcsec': [0.1, -0.2]}}),
            format_calibration(params, C)]


def stand_seeds() -> list[str]:
    """Return valid stand parameter files (node section, ``/**``, both)."""
    required = {'gamma_deg': 45.0, 'delta_arcsec': 25.3, 'g_local_mps2': 9.81921,
                'level_arcsec': [0.1, -0.2]}
    full = dict(required, chi_mode='fixed', chi_arcsec=3.0, plan='time_symmetric',
                plan_step_deg=22.5, min_windows=12, drift=True, output_dir='/tmp/x')
    dump = lambda d: yaml.dump(d, Dumper=_DUMPER, sort_keys=False)  # noqa: E731
    return [dump({'bacal_estimator': {'ros__parameters': required}}),
            dump({'/**': {'ros__parameters': dict(full, use_sim_time=True)}}),
            dump({'/**': {'ros__parameters': {'use_sim_time': True, 'gamma_deg': 40.0}},
                  '/bacal_estimator': {'ros__parameters': required}})]


# ------------------------------------------------------------------ mutators

INTERESTING_BYTES = [b'\x00', b'\xff', b'\n', b'\r', b'\r\n', b',', b'"', b' ', b'-', b'.',
                     b'e', b'+', b'nan', b'inf', b'1e999', b'9' * 400, SYNC, SYNC[:1], b'\xa5',
                     b'\xc3\xa9', b'\xe2\x80\xb3', b'\xb0', b'OK', b'ERR ', b'*', b'&a ',
                     b'*a', b'!!', b'!!python/object:os.system ', b'? ', b'<<: ', b'- ', b': ',
                     b'{', b'}', b'[', b']', b'\t', b'%YAML 1.1\n', b'---\n', b'...\n', b'#',
                     b'.nan', b'.inf', b'-.inf', b'0x7fffffff', b'2001-13-45', b'1:20:30',
                     b'~', b'null', b'yes', b'!!binary ', b'!!set ', b'!!timestamp ']


class Mutator:
    """Seeded byte-level mutations of a list of valid inputs."""

    def __init__(self, seeds: list[bytes], rng: random.Random) -> None:
        self.seeds = seeds
        self.rng = rng
        self.ops: list[Callable[[bytearray], None]] = [
            self.flip_bit, self.set_byte, self.delete, self.insert_random,
            self.insert_interesting, self.duplicate, self.truncate, self.splice]

    def __call__(self) -> bytes:
        """Return one input: a seed with 1-6 mutations, or (1 in 20) random bytes."""
        rng = self.rng
        if rng.random() < 0.05:
            return rng.randbytes(rng.randrange(0, 300))
        data = bytearray(rng.choice(self.seeds))
        for _ in range(rng.choice((1, 1, 1, 2, 2, 3, 4, 6))):
            rng.choice(self.ops)(data)
        return bytes(data)

    def _pos(self, data: bytearray) -> int:
        return self.rng.randrange(len(data) + 1)

    def flip_bit(self, data: bytearray) -> None:
        if data:
            i = self.rng.randrange(len(data))
            data[i] ^= 1 << self.rng.randrange(8)

    def set_byte(self, data: bytearray) -> None:
        if data:
            data[self.rng.randrange(len(data))] = self.rng.randrange(256)

    def delete(self, data: bytearray) -> None:
        i = self._pos(data)
        del data[i:i + self.rng.randrange(1, 32)]

    def insert_random(self, data: bytearray) -> None:
        i = self._pos(data)
        data[i:i] = self.rng.randbytes(self.rng.randrange(1, 16))

    def insert_interesting(self, data: bytearray) -> None:
        i = self._pos(data)
        data[i:i] = self.rng.choice(INTERESTING_BYTES)

    def duplicate(self, data: bytearray) -> None:
        i = self._pos(data)
        data[i:i] = data[i:i + self.rng.randrange(1, 64)] * self.rng.randrange(1, 4)

    def truncate(self, data: bytearray) -> None:
        del data[self._pos(data):]

    def splice(self, data: bytearray) -> None:
        other = self.rng.choice(self.seeds)
        i, j = self._pos(data), self.rng.randrange(len(other) + 1)
        data[i:] = other[j:]


def _evil_values(rng: random.Random) -> list[Any]:
    """Return values of every wrong kind; the containers among them are never mutated."""
    bombs: list[Any] = []
    for levels in (3, 5, 8):
        bomb: Any = ['lol'] * 9
        for _ in range(levels):
            bomb = [bomb] * 9
        bombs.append(bomb)
    deeps: list[Any] = []
    for levels in (5, 60, 300):
        deep: Any = 1.0
        for _ in range(levels):
            deep = [deep] if rng.random() < 0.5 else {'k': deep}
        deeps.append(deep)
    return [*bombs, *deeps, None, True, False, 0, -1, 1, 2 ** 64, 10 ** 400, 1e308, -1e308,
            float('nan'), float('inf'), float('-inf'), 5e-324, '', 'x' * rng.randrange(1, 5000),
            'accepted',
            'not_accepted', 'fixed', 'estimate', [], {}, [1.0, 2.0], [0.1, 0.2, 0.3],
            {'value': 1.0}, datetime.date(2020, 1, 1), b'\x00\xff', {1, 2},
            {'value': 1.0, 'sigma': -1.0, 'unit': 'ug'}, [[1.0, 0, 0], [0, 1.0, 0], [0, 0]]]


def _copy(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _copy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_copy(v) for v in value]
    return value


def _slots(doc: Any, limit: int = 400, frozen: frozenset[int] = frozenset()
           ) -> list[tuple[Any, Any]]:
    """Return (container, key) of the nodes of a document, breadth first, at most ``limit``.

    Containers whose ``id`` is in ``frozen`` (the shared wrong values) are not entered.
    """
    out: list[tuple[Any, Any]] = []
    queue = [doc]
    while queue and len(out) < limit:
        node = queue.pop(0)
        items = node.items() if isinstance(node, dict) else enumerate(node)
        for key, value in items:
            out.append((node, key))
            if isinstance(value, (dict, list)) and value and id(value) not in frozen:
                queue.append(value)
    return out


class TreeMutator:
    """Seeded structure mutations of parsed YAML documents (mappings of mappings and lists)."""

    def __init__(self, docs: list[Any], known_keys: list[str], rng: random.Random) -> None:
        self.docs = docs
        self.keys = known_keys
        self.rng = rng
        self.evil = _evil_values(rng)
        self.frozen = frozenset(id(v) for v in self.evil)

    def __call__(self) -> Any:
        """Return one mutated document (a copy of a seed with 1-4 changes)."""
        rng = self.rng
        doc = _copy(rng.choice(self.docs))
        for _ in range(rng.choice((1, 1, 2, 3, 4))):
            slots = _slots(doc, frozen=self.frozen)
            if not slots:
                return rng.choice(self.evil)
            node, key = rng.choice(slots)
            op = rng.randrange(6)
            if op <= 1:
                node[key] = rng.choice(self.evil)
            elif op == 2:
                del node[key]
            elif op == 3 and isinstance(node, dict):
                node[rng.choice(self.keys + [7, None, 'x' * 300, 'unknown'])] = rng.choice(
                    _evil_values(rng))
            elif op == 4:
                node[key] = [node[key]] if rng.random() < 0.5 else {'value': node[key]}
            else:
                value = node[key]
                try:
                    node[key] = rng.choice(self.evil) if not isinstance(value, (int, float)) \
                        else value * rng.choice((-1, 0, 1e6, 1e300, 10 ** 30))
                except OverflowError:
                    node[key] = rng.choice(self.evil)
                if isinstance(value, str):
                    node[key] = value[:rng.randrange(len(value) + 1)] + rng.choice(('', 'x'))
        return doc


def _dump(doc: Any) -> str:
    try:
        return yaml.dump(doc, Dumper=_DUMPER, sort_keys=False, default_flow_style=None)
    except (RecursionError, yaml.YAMLError, ValueError):
        return 'format: bacal-calibration/1\n'


def resign(text: str) -> str:
    """Return ``text`` with its checksum line replaced by the checksum of what is above it."""
    cut = text.rfind('checksum:')
    body = text[:cut] if cut >= 0 else text
    if body and not body.endswith('\n'):
        body += '\n'
    return body + f'checksum: {checksum_of(body)}\n'


def _yaml_specials(rng: random.Random) -> str:
    """Return a text YAML reader stress: an alias bomb, deep nesting, or huge scalars."""
    kind = rng.randrange(4)
    if kind == 0:
        lines = ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
        for i in range(1, rng.randrange(4, 12)):
            lines.append(f'a{i}: &a{i} [' + ','.join([f'*a{i - 1}'] * 9) + ']')
        return '\n'.join(lines) + f'\nformat: *a{len(lines) - 1}\n'
    if kind == 1:
        n = rng.choice((100, 900, 2000, 20000))
        return 'format: ' + '[' * n + ']' * n + '\n'
    if kind == 2:
        n = rng.choice((50, 500))
        return ''.join('  ' * i + f'k{i}:\n' for i in range(n)) + '  ' * n + 'v\n'
    return f'format: {"9" * rng.choice((10, 4301, 50000))}\nx: 1.{"0" * 5000}e+99999\n'


# ------------------------------------------------------------------ targets

class _Port:
    """A transport whose bytes are all waiting, as pyserial's ``in_waiting`` reports them."""

    def __init__(self, data: bytes) -> None:
        self.data = data

    @property
    def in_waiting(self) -> int:
        return len(self.data)

    def read(self, size: int = 1) -> bytes:
        out, self.data = self.data[:size], self.data[size:]
        return out


def _cuts(data: bytes, rng: random.Random) -> Iterator[bytes]:
    pos = 0
    while pos < len(data):
        n = rng.choice((1, 3, 25, 64, 4096))
        yield data[pos:pos + n]
        pos += n


def accel_stream(data: bytes, rng: random.Random) -> None:
    """Feed a stream in random pieces; check that every byte received is accounted for."""
    decoder = FrameDecoder()
    frames = 0
    for piece in _cuts(data, rng):
        frames += len(decoder.feed(piece))
    s = decoder.stats
    taken = FRAME_SIZE * (s.frames_ok + s.frames_malformed)
    if s.bytes_received != s.bytes_discarded + taken + decoder.buffered or frames != s.frames_ok:
        raise AssertionError(f'bytes not accounted for: {s} buffered {decoder.buffered}')


def accel_frame(data: bytes, rng: random.Random) -> None:
    """Decode one frame (the input cut to a frame's size half the time)."""
    decode_frame(data[:FRAME_SIZE] if rng.random() < 0.5 else data)


_SCPI = ScpiCodec()
_SCPI_PARSERS = (_SCPI.decode_measure, _SCPI.decode_identify, _SCPI.decode_status,
                 _SCPI.decode_ack, parse_angle, parse_system_error, parse_command)


def scpi(data: bytes, rng: random.Random) -> None:
    """Split into lines as the driver and the device do; parse each line every way.

    Every line is parsed; the first typed error, if any, is raised at the end.
    """
    splitter = LineSplitter(MAX_LINE)
    first: list[TableProtocolError] = []
    for piece in _cuts(data, rng):
        try:
            splitter.feed(piece)
        except TableProtocolError as exc:
            first.append(exc)
        line = splitter.pop()
        while line is not None:
            for parse in _SCPI_PARSERS:
                try:
                    parse(line)
                except TableProtocolError as exc:
                    first.append(exc)
            line = splitter.pop()
    if first:
        raise first[0]


_DISPLAY = DisplayCodec()


def display(data: bytes, rng: random.Random) -> None:
    """Read the readings of a typed stream as the driver does, to its end (first error raised)."""
    stream = ReadingStream(_Port(data), _DISPLAY)
    first: list[TableProtocolError] = []
    for _ in range(len(data) + 2):
        try:
            if stream.read() is None and not stream.splitter.pending():
                break
        except TableProtocolError as exc:
            first.append(exc)
    if first:
        raise first[0]


def _text(data: bytes) -> str:
    return data.decode('utf-8', errors='replace')


def calfile_text(text: str, rng: random.Random) -> None:
    """Read a calibration file from text."""
    read_calibration(text)


def calfile_doc(doc: Any, rng: random.Random) -> None:
    """Check a parsed calibration file (the checksum matching half the time)."""
    body = 'body\n'
    calibration_from_document(doc, body, checksum_of(body) if rng.random() < 0.5 else 'x')


def _build(config: StandConfig) -> None:
    config.stand(), config.run_settings(), config.plan(), config.options(), config.priors()


def stand_text(text: str, rng: random.Random) -> None:
    """Read a stand file and build everything the estimator builds from it."""
    _build(StandConfig.from_values(load_parameter_file(text)))


def stand_doc(doc: Any, rng: random.Random) -> None:
    """Check a parsed stand file and build everything from it."""
    _build(StandConfig.from_values(parameters_from_document(doc, 'fuzz')))


class Target:
    """A fuzz target: its input generator, the function, and the errors it may raise."""

    def __init__(self, name: str, run: Callable[[Any, random.Random], None],
                 make: Callable[[random.Random], Callable[[], Any]],
                 typed: tuple[type[BaseException], ...]) -> None:
        self.name = name
        self.run = run
        self.make = make
        self.typed = typed


def _text_inputs(seeds: list[str], resigned: bool) -> Callable[[random.Random], Callable[[], Any]]:
    def make(rng: random.Random) -> Callable[[], Any]:
        raw = Mutator([s.encode() for s in seeds], rng)
        docs = [yaml.safe_load(_body(s)) for s in seeds]
        tree = TreeMutator(docs, _known_keys(docs), rng)

        def one() -> str:
            r = rng.random()
            if r < 0.05:
                text = _yaml_specials(rng)
            elif r < 0.5:
                text = _dump(tree())
            else:
                text = _text(raw())
            return resign(text) if resigned and rng.random() < 0.5 else text
        return one
    return make


def _body(text: str) -> str:
    cut = text.rfind('checksum:')
    return text if cut < 0 else text[:cut]


def _doc_inputs(seeds: list[str]) -> Callable[[random.Random], Callable[[], Any]]:
    def make(rng: random.Random) -> Callable[[], Any]:
        docs = [yaml.safe_load(_body(s)) for s in seeds]
        return TreeMutator(docs, _known_keys(docs), rng)
    return make


def _known_keys(docs: list[Any]) -> list[str]:
    keys: set[str] = set()
    for doc in docs:
        keys.update(str(k) for node, k in _slots(doc, 10_000) if isinstance(node, dict))
    return sorted(keys)


def _byte_inputs(seeds: Callable[[], list[bytes]]) -> Callable[[random.Random],
                                                               Callable[[], Any]]:
    return lambda rng: Mutator(seeds(), rng)


def targets() -> dict[str, Target]:
    """Return every fuzz target by name."""
    accel = (AccelProtocolError,)
    table = (TableProtocolError,)
    cal = (CalibrationFileError,)
    stand = (StandConfigError,)
    return {t.name: t for t in (
        Target('accel-stream', accel_stream, _byte_inputs(accel_seeds), ()),
        Target('accel-frame', accel_frame, _byte_inputs(accel_seeds), accel),
        Target('scpi', scpi, _byte_inputs(scpi_seeds), table),
        Target('display', display, _byte_inputs(display_seeds), table),
        Target('calfile-text', calfile_text, _text_inputs(calibration_seeds(), True), cal),
        Target('calfile-doc', calfile_doc, _doc_inputs(calibration_seeds()), cal),
        Target('stand-text', stand_text, _text_inputs(stand_seeds(), False), stand),
        Target('stand-doc', stand_doc, _doc_inputs(stand_seeds()), stand))}


# ------------------------------------------------------------------ the loop

def _alarm(signum: int, frame: Any) -> None:
    raise Hang(f'input ran longer than {HANG_S:g} s')


def fuzz(target: Target, count: int, seed: int = 1) -> dict[str, Any]:
    """
    Run ``count`` inputs through ``target``; return what happened.

    Returns
    -------
    dict
        ``count``, ``time_s``, ``inputs_per_s``, ``max_input_s``, ``errors`` (typed error class
        name -> count), ``ok`` (inputs that raised nothing), ``crashes`` and ``hangs`` (counts),
        ``crash_examples`` (up to 5: the input's repr, the exception and its traceback's last
        line).
    """
    rng = random.Random(seed)
    make = target.make(rng)
    errors: dict[str, int] = {}
    crashes: list[dict[str, str]] = []
    n_crash = n_hang = ok = 0
    slowest = 0.0
    previous = signal.signal(signal.SIGALRM, _alarm)
    start = time.perf_counter()
    try:
        for _ in range(count):
            value = make()
            t0 = time.perf_counter()
            signal.setitimer(signal.ITIMER_REAL, HANG_S)
            try:
                target.run(value, rng)
                ok += 1
            except target.typed as exc:
                name = type(exc).__name__
                errors[name] = errors.get(name, 0) + 1
            except Hang:
                n_hang += 1
                crashes.append(_example(value, 'hang'))
            except Exception as exc:  # noqa: B902: anything untyped is what the fuzzer looks for
                n_crash += 1
                if len(crashes) < 5:
                    crashes.append(_example(value, f'{type(exc).__name__}: {exc}'[:300],
                                            traceback.format_exc().splitlines()[-3:]))
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
            slowest = max(slowest, time.perf_counter() - t0)
    finally:
        signal.signal(signal.SIGALRM, previous)
    elapsed = time.perf_counter() - start
    return {'count': count, 'seed': seed, 'time_s': round(elapsed, 3),
            'inputs_per_s': round(count / elapsed, 1) if elapsed else None,
            'max_input_s': round(slowest, 4), 'ok': ok, 'errors': dict(sorted(errors.items())),
            'crashes': n_crash, 'hangs': n_hang, 'crash_examples': crashes[:5]}


#: Seed distance between the shards of one target.
SHARD_SEED_STEP = 1_000_003


def _shard(name: str, count: int, seed: int) -> dict[str, Any]:
    return fuzz(targets()[name], count, seed)


def fuzz_parallel(name: str, count: int, seed: int = 1, jobs: int = 1) -> dict[str, Any]:
    """
    Run `fuzz` of the target ``name`` in ``jobs`` processes; return the shards' sums.

    ``time_s`` and ``inputs_per_s`` are of the wall time of the whole; ``seed`` is the list of
    the shards' seeds when there is more than one.
    """
    if jobs <= 1:
        return fuzz(targets()[name], count, seed)
    sizes = [count // jobs + (k < count % jobs) for k in range(jobs)]
    seeds = [seed + SHARD_SEED_STEP * k for k in range(jobs)]
    start = time.perf_counter()
    with ProcessPoolExecutor(jobs) as pool:
        shards = list(pool.map(_shard, [name] * jobs, sizes, seeds))
    elapsed = time.perf_counter() - start
    errors: dict[str, int] = {}
    for shard in shards:
        for kind, n in shard['errors'].items():
            errors[kind] = errors.get(kind, 0) + n
    return {'count': count, 'seed': seeds, 'jobs': jobs, 'time_s': round(elapsed, 3),
            'inputs_per_s': round(count / elapsed, 1),
            'max_input_s': max(shard['max_input_s'] for shard in shards),
            'ok': sum(shard['ok'] for shard in shards), 'errors': dict(sorted(errors.items())),
            'crashes': sum(shard['crashes'] for shard in shards),
            'hangs': sum(shard['hangs'] for shard in shards),
            'crash_examples': [e for shard in shards for e in shard['crash_examples']][:5]}


def _seeds(result: dict[str, Any]) -> list[int]:
    seed = result['seed']
    return list(seed) if isinstance(seed, list) else [seed]


def accumulate(before: dict[str, Any], more: dict[str, Any]) -> dict[str, Any]:
    """
    Return the figures of ``before`` and of a further run ``more`` of the same target together.

    Counts, times and errors add up, ``seed`` lists every seed, ``inputs_per_s`` is of the
    summed wall time. Raises ValueError when a seed of ``more`` is one of ``before``: its
    inputs would be the ones already run.
    """
    old, new = _seeds(before), _seeds(more)
    if set(old) & set(new):
        raise ValueError(f'seed {sorted(set(old) & set(new))} already run (seeds {old}); a '
                         'further run needs new seeds to fuzz new inputs')
    errors = dict(before['errors'])
    for kind, n in more['errors'].items():
        errors[kind] = errors.get(kind, 0) + n
    count = before['count'] + more['count']
    time_s = round(before['time_s'] + more['time_s'], 3)
    return {'count': count, 'seed': old + new, 'runs': before.get('runs', 1) + 1,
            'time_s': time_s, 'inputs_per_s': round(count / time_s, 1),
            'max_input_s': max(before['max_input_s'], more['max_input_s']),
            'ok': before['ok'] + more['ok'], 'errors': dict(sorted(errors.items())),
            'crashes': before['crashes'] + more['crashes'],
            'hangs': before['hangs'] + more['hangs'],
            'crash_examples': (before['crash_examples'] + more['crash_examples'])[:5]}


def _example(value: Any, what: str, where: list[str] | None = None) -> dict[str, Any]:
    text = repr(value) if isinstance(value, (bytes, str)) else _dump(value)
    return {'input': text[:400], 'error': what, 'where': where or []}


def markdown(results: dict[str, dict[str, Any]]) -> str:
    """Return the result table."""
    rows = ['| target | inputs | time, s | inputs/s | slowest input, s | no error | typed '
            'errors (by type) | crashes | hangs |', '|---|---:|---:|---:|---:|---:|---|---:|---:|']
    for name, r in results.items():
        errors = ', '.join(f'{k} {v}' for k, v in r['errors'].items()) or '—'
        rows.append(f'| {name} | {r["count"]:,} | {r["time_s"]:.1f} | {r["inputs_per_s"]:,.0f} '
                    f'| {r["max_input_s"]:.3f} | {r["ok"]:,} | {errors} | {r["crashes"]} | '
                    f'{r["hangs"]} |')
    return '\n'.join(rows) + '\n'


def main() -> int:
    """Run the long fuzz and write bench/fuzz.md and bench/fuzz.json."""
    names = list(targets())
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--count', type=int, default=1_000_000, help='inputs per target')
    parser.add_argument('--seed', type=int, default=1, help='seed of every target')
    parser.add_argument('--target', choices=names, nargs='+', default=names,
                        help='targets to run (default: all)')
    parser.add_argument('--counts', nargs='*', default=[], metavar='TARGET=N',
                        help='per-target counts overriding --count')
    parser.add_argument('--jobs', type=int, default=1,
                        help='processes per target (the count split between them)')
    parser.add_argument('--merge', action='store_true',
                        help='keep the other targets of the bench/fuzz.json already written')
    parser.add_argument('--add', action='store_true',
                        help='add this run to the figures of its targets already written (with '
                             'a --seed none of them used; implies --merge)')
    args = parser.parse_args()
    counts = {k: int(v) for k, v in (c.split('=', 1) for c in args.counts)}
    results: dict[str, dict[str, Any]] = {}
    if (args.merge or args.add) and (benchlib.BENCH / 'fuzz.json').is_file():
        results = json.loads((benchlib.BENCH / 'fuzz.json').read_text())['figures']['targets']
    for name in args.target:
        seeds = [args.seed + SHARD_SEED_STEP * k for k in range(max(args.jobs, 1))]
        if args.add and name in results and set(seeds) & set(_seeds(results[name])):
            parser.error(f'--add: {name} already ran seed(s) '
                         f'{sorted(set(seeds) & set(_seeds(results[name])))}; choose another '
                         '--seed')
        run = fuzz_parallel(name, counts.get(name, args.count), args.seed, args.jobs)
        results[name] = (accumulate(results[name], run) if args.add and name in results
                         else run)
        r = results[name]
        print(f'{name}: {r["count"]} inputs in {r["time_s"]:.0f} s, {r["crashes"]} crashes, '
              f'{r["hangs"]} hangs', flush=True)
        _write(results)
    return 1 if any(r['crashes'] or r['hangs'] for r in results.values()) else 0


def _write(results: dict[str, dict[str, Any]]) -> None:
    """Write the results so far (after each target, so a stopped run keeps what it measured)."""
    note = ("\nEvery input either returned or raised its module's typed error; a crash is any "
            'other exception, a hang an input over '
            f'{HANG_S:g} s. The `-doc` targets check parsed documents (no PyYAML), the `-text` '
            "targets read text through the readers' loader (libyaml's parser, PyYAML's "
            'constructor). Time and inputs/s are of the wall clock; a target run in J '
            'processes (`--jobs`) lists J seeds, and a target run several times (`--add`, new '
            'seeds) sums the runs.\n')
    benchlib.write_results('fuzz', {'targets': results, 'hang_s': HANG_S},
                           markdown(results) + note, title='Fuzzing: decoders and file readers')


if __name__ == '__main__':
    sys.exit(main())
