"""The shipped config and launch file agree with the node."""

from pathlib import Path

import yaml

from bacal_accel.accel_node import PARAMETERS

PKG = Path(__file__).resolve().parents[1]


def test_config_sets_every_parameter_to_its_default_with_a_comment():
    text = (PKG / 'config' / 'accel.yaml').read_text()
    params = yaml.safe_load(text)['accel_driver']['ros__parameters']
    defaults = {spec.name: spec.default for spec in PARAMETERS}
    assert set(params) == set(defaults)
    for name, value in params.items():
        assert value == defaults[name], name
        assert type(value) is type(defaults[name]), name
    for line in text.splitlines():
        if line.startswith('    ') and ':' in line and not line.strip().startswith('#'):
            assert '#' in line, f'no comment: {line}'


def test_launch_file_compiles():
    path = PKG / 'launch' / 'accel.launch.py'
    compile(path.read_text(), str(path), 'exec')  # no .pyc left in the source tree
