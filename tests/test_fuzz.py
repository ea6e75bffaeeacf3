"""CI-sized seeded fuzzing of the device decoders and the file readers (long run: bench/fuzz.py).

Every target must answer each mutated input by returning or by its module's typed error: no
other exception, no hang. The regression cases below are the inputs the fuzzer found crashing or
hanging a reader before it was fixed.
"""

from pathlib import Path
import sys
from typing import Any

import pytest

from bacal_core.files.calfile import CalibrationFileError, read_calibration
from bacal_core.files.yamlio import brief, parse_yaml, read_source, YamlSourceError
from bacal_core.run.config import (load_parameter_file, parameters_from_document, StandConfig,
                                   StandConfigError)

sys.path.append(str(Path(__file__).resolve().parents[1] / 'bench'))
import fuzz  # noqa: E402, I100

#: Inputs per target: a few thousand, fewer where PyYAML's pure-Python parser runs per input.
COUNTS = {'accel-stream': 3000, 'accel-frame': 5000, 'scpi': 2000, 'display': 3000,
          'calfile-doc': 2000, 'stand-doc': 2000, 'calfile-text': 150, 'stand-text': 400}


@pytest.mark.parametrize('name', sorted(COUNTS))
def test_only_typed_errors_never_a_crash_or_a_hang(name):
    target = fuzz.targets()[name]
    result = fuzz.fuzz(target, COUNTS[name], seed=11)
    assert result['crashes'] == 0 and result['hangs'] == 0, result['crash_examples']
    assert result['ok'] + sum(result['errors'].values()) == COUNTS[name]
    if target.typed:
        # the mutations reach the checks: both valid inputs and rejected ones occur
        assert result['errors'], result
    if name != 'calfile-text':
        assert result['ok'] > 0, result


def test_the_inputs_are_seeded():
    target = fuzz.targets()['stand-doc']
    assert fuzz.fuzz(target, 300, seed=5)['errors'] == fuzz.fuzz(target, 300, seed=5)['errors']


def test_stream_accounting_is_checked():
    """The accel-stream target itself fails when bytes go unaccounted for."""
    data = b''.join(fuzz.accel_seeds())
    fuzz.accel_stream(data, fuzz.random.Random(1))

    class Leaky(fuzz.FrameDecoder):
        def feed(self, data):
            self.stats.bytes_received += 1
            return super().feed(data)

    original = fuzz.FrameDecoder
    fuzz.FrameDecoder = Leaky
    try:
        with pytest.raises(AssertionError, match='bytes not accounted for'):
            fuzz.accel_stream(data, fuzz.random.Random(1))
    finally:
        fuzz.FrameDecoder = original


@pytest.mark.parametrize('text, message', [
    ('format: ' + '[' * 900 + ']' * 900 + '\n', 'flow collections nested deeper than 64'),
    (''.join('  ' * i + f'k{i}:\n' for i in range(300)) + '  ' * 300 + 'v\n',
     'line 66 is indented beyond column 128'),
    (''.join('  ' * i + '-\n' for i in range(300)) + '  ' * 300 + 'v\n',
     'line 66 is indented beyond column 128'),
    ('a: ' + '9' * 5000 + '\n', r"line 1: cannot read '999.*' as int \(Exceeds the limit "
     r'\(4300 digits\)'),
    ('a: 2001-13-45\n', r"line 1: cannot read '2001-13-45' as timestamp \(month must be in "),
    ('a: 1\nb: [!!timestamp 0.1]\n',
     r"line 2: cannot read '0.1' as timestamp \(not of the form the tag needs\)"),
])
def test_yaml_that_hung_or_crashed_the_loader_is_refused_by_name(text, message):
    with pytest.raises(YamlSourceError, match='^stand text: not valid YAML: ' + message):
        parse_yaml(text, 'stand text')


def test_a_path_with_a_nul_byte_is_a_read_error():
    with pytest.raises(YamlSourceError, match='cannot read the parameter file: embedded null'):
        read_source('a\0b.yaml', 'parameter')
    with pytest.raises(CalibrationFileError, match='cannot read the calibration file'):
        read_calibration('x' * 5000)


def test_an_alias_bomb_is_named_in_bounded_words():
    bomb: list[Any] = ['lol'] * 9
    for _ in range(9):
        bomb = [bomb] * 9            # 9**10 leaves if printed in full
    assert len(brief(bomb)) < 1000
    assert brief(10 ** 5000) == '<integer of 16610 bits>'
    lines = ['a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]']
    lines += [f'a{i}: &a{i} [' + ', '.join([f'*a{i - 1}'] * 9) + ']' for i in range(1, 10)]
    text = ('bacal_estimator:\n  ros__parameters:\n    gamma_deg: *a9\n    delta_arcsec: 1.0\n'
            '    g_local_mps2: 9.81\n    level_arcsec: [0.0, 0.0]\n')
    with pytest.raises(StandConfigError, match=r'^gamma_deg must be a float \(deg\), got \[\['):
        StandConfig.from_values(load_parameter_file('\n'.join(lines) + '\n' + text))


def test_a_huge_integer_is_refused_by_name_not_by_overflow():
    doc: dict[str, Any] = {'bacal_estimator': {'ros__parameters': {
        'gamma_deg': 45.0, 'delta_arcsec': 1.0, 'g_local_mps2': 9.81,
        'level_arcsec': [0.0, 0.0], 'min_windows': 10 ** 400}}}
    with pytest.raises(StandConfigError, match=r'min_windows=<integer of 1329 bits> is outside '
                       r'\[2, 1e\+06\]'):
        StandConfig.from_values(parameters_from_document(doc, 'stand'))
    doc['bacal_estimator']['ros__parameters'][7] = 1.0
    with pytest.raises(StandConfigError, match=r'unknown parameter\(s\) 7 in the '):
        parameters_from_document(doc, 'stand')


def test_a_further_run_adds_to_the_figures_and_needs_new_seeds():
    target = fuzz.targets()['accel-frame']
    first, second = fuzz.fuzz(target, 200, seed=3), fuzz.fuzz(target, 300, seed=4)
    both = fuzz.accumulate(first, second)
    assert both['count'] == 500 and both['seed'] == [3, 4] and both['runs'] == 2
    assert both['ok'] + sum(both['errors'].values()) == 500
    assert both['time_s'] == pytest.approx(first['time_s'] + second['time_s'], abs=2e-3)
    with pytest.raises(ValueError, match=r'seed \[4\] already run \(seeds \[3, 4\]\)'):
        fuzz.accumulate(both, fuzz.fuzz(target, 10, seed=4))
