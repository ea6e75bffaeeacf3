"""The shipped config, launch file and backoff agree with the node."""

from pathlib import Path

import pytest
import yaml

from bacal_accel.accel_driver import PARAMETERS
from bacal_accel.backoff import Backoff

PKG = Path(__file__).resolve().parents[1]


def test_config_sets_every_parameter_to_its_default_with_a_comment():
    text = (PKG / 'config' / 'accel.yaml').read_text()
    params = yaml.safe_load(text)['accel_driver']['ros__parameters']
    assert set(params) == set(PARAMETERS)
    for name, value in params.items():
        assert value == PARAMETERS[name][0], name
        assert type(value) is type(PARAMETERS[name][0]), name
    for line in text.splitlines():
        if line.startswith('    ') and ':' in line and not line.strip().startswith('#'):
            assert '#' in line, f'no comment: {line}'


def test_launch_file_compiles():
    path = PKG / 'launch' / 'accel.launch.py'
    compile(path.read_text(), str(path), 'exec')  # no .pyc left in the source tree


def test_backoff_doubles_up_to_the_limit_and_resets():
    b = Backoff(0.25, 1.5)
    assert [b.next_delay() for _ in range(5)] == [0.25, 0.5, 1.0, 1.5, 1.5]
    assert b.attempts == 5
    b.reset()
    assert b.next_delay() == 0.25


def test_backoff_does_not_overflow():
    b = Backoff(0.1, 10.0)
    for _ in range(5000):
        delay = b.next_delay()
    assert delay == 10.0


@pytest.mark.parametrize('args, match', [
    ((0.0, 1.0), 'initial_s must be positive and finite, got 0.0'),
    ((2.0, 1.0), 'max_s=1.0 must be finite and at least initial_s=2.0'),
    ((1.0, 2.0, 0.5), 'factor must be at least 1, got 0.5'),
])
def test_backoff_validation(args, match):
    with pytest.raises(ValueError, match=match):
        Backoff(*args)
