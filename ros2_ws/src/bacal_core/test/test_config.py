"""Stand parameter file: the shipped YAML, section rules, type and range checks."""

import dataclasses
import math
from pathlib import Path

import pytest
import yaml

from bacal_core.run.config import (format_parameter_file, group_names, GROUPS,
                                   load_parameter_file, PARAMETERS, StandConfig, StandConfigError)
from bacal_core.run.settings import RunSettings
from bacal_core.units import ARCSEC

STAND_YAML = (Path(__file__).resolve().parents[2] / 'bacal_bringup' / 'config'
              / 'virtual_stand.yaml')
REQUIRED = {'delta_arcsec': 25.0, 'g_local_mps2': 9.8192, 'level_arcsec': [0.3, -0.2]}


def text(params, key='bacal_estimator'):
    return yaml.safe_dump({key: {'ros__parameters': params}})


def test_the_shipped_stand_file_gives_every_parameter_with_a_comment():
    values = load_parameter_file(STAND_YAML)
    # noise_floor_ug is shown commented out: set, it overrides the floor estimated from the run.
    assert sorted(values) == sorted(p.name for p in PARAMETERS if p.name != 'noise_floor_ug')
    assert '    # noise_floor_ug: ' in STAND_YAML.read_text()
    for line in STAND_YAML.read_text().splitlines():
        if ':' in line and line.startswith('    ') and not line.strip().startswith('#'):
            assert '  # ' in line, f'no comment on {line!r}'
    config = StandConfig.from_values(values)
    assert config.stand().gamma == pytest.approx(math.radians(45.0))
    assert config.run_settings().settle_s == 60.0 and config.run_settings().dwell_s == 200.0
    assert len(config.plan().positions) == 28


def test_values_build_the_stand_options_and_priors():
    config = StandConfig.from_values({**REQUIRED, 'chi_mode': 'fixed', 'chi_arcsec': 8.0})
    stand = config.stand()
    assert stand.lambdas == pytest.approx((0.3 * ARCSEC, -0.2 * ARCSEC))
    assert stand.delta == pytest.approx(25.0 * ARCSEC)
    assert stand.chi_known == pytest.approx(8.0 * ARCSEC)
    assert config.options_kwargs()['chi_mode'] == 'fixed'
    assert config.priors_kwargs()['chi_sigma_arcsec'] == 0.5
    free = StandConfig.from_values(REQUIRED)
    assert free.stand().chi_known is None and free.priors_kwargs()['chi_sigma_arcsec'] is None
    attested = StandConfig.from_values({**REQUIRED, 'chi_arcsec': 8.0})
    assert attested.options_kwargs()['chi_mode'] == 'estimate'
    assert attested.stand().chi_known == pytest.approx(8.0 * ARCSEC)
    assert attested.priors_kwargs()['chi_sigma_arcsec'] == 0.5


def test_the_noise_floor_is_estimated_unless_the_stand_file_sets_it():
    assert StandConfig.from_values(REQUIRED)['noise_floor_ug'] is None
    config = StandConfig.from_values({**REQUIRED, 'noise_floor_ug': 0.0})
    assert config['noise_floor_ug'] == 0.0


def test_the_node_section_overrides_the_wildcard_and_other_nodes_keys_are_ignored():
    data = {'/**': {'ros__parameters': {**REQUIRED, 'dwell_s': 100.0, 'port': '/dev/ttyS0'}},
            'bacal_estimator': {'ros__parameters': {'dwell_s': 50.0, 'use_sim_time': True}}}
    values = load_parameter_file(yaml.safe_dump(data))
    assert values['dwell_s'] == 50.0 and 'port' not in values and 'use_sim_time' not in values


def test_with_overrides_replaces_and_rechecks():
    config = StandConfig.from_values(REQUIRED).with_overrides({'level_arcsec': [1.0, 2.0]})
    assert config['level_arcsec'] == [1.0, 2.0]
    with pytest.raises(StandConfigError, match='level_arcsec must hold 2 values, got 1'):
        config.with_overrides({'level_arcsec': [1.0]})


def test_the_groups_build_the_run_settings_options_and_priors_without_a_hand_list():
    config = StandConfig.from_values(REQUIRED)
    assert set(group_names('run')) >= {f.name for f in dataclasses.fields(RunSettings)}
    assert {'plan', 'plan_step_deg', 'plan_half_range_deg', 'noise_floor_ug'} <= \
        set(group_names('run'))
    assert set(config.options_kwargs()) == set(group_names('options'))
    assert config.priors_kwargs()['chi_sigma_arcsec'] is None
    assert all(p.group in GROUPS for p in PARAMETERS)


def test_a_partial_parameter_file_holds_only_the_given_values_and_is_checked():
    text = format_parameter_file(REQUIRED)
    assert load_parameter_file(text) == REQUIRED
    with pytest.raises(StandConfigError, match=r'required stand parameter\(s\) not set'):
        format_parameter_file({'gamma_deg': 45.0})


def test_the_block_frame_id_is_in_the_section_every_node_reads():
    shipped = yaml.safe_load(STAND_YAML.read_text())
    # the accelerometer driver reads '/**' too: both take the one value
    assert shipped['/**']['ros__parameters'] == {'frame_id': 'accel_block'}
    assert 'frame_id' not in shipped['bacal_estimator']['ros__parameters']
    assert StandConfig.from_values(REQUIRED)['frame_id'] == 'accel_block'
    doc = yaml.safe_load(format_parameter_file({**REQUIRED, 'frame_id': 'foo'}))
    assert doc['/**'] == {'ros__parameters': {'frame_id': 'foo'}}
    assert load_parameter_file(yaml.safe_dump(doc)) == {**REQUIRED, 'frame_id': 'foo'}
    assert '/**' not in yaml.safe_load(format_parameter_file(REQUIRED))


def test_to_yaml_round_trips():
    config = StandConfig.from_values(REQUIRED)
    again = StandConfig.from_values(load_parameter_file(config.to_yaml()))
    assert dict(again.values) == dict(config.values)


@pytest.mark.parametrize('params,match', [
    ({'gamma_deg': 45.0}, r'required stand parameter\(s\) not set: delta_arcsec, '
     r'g_local_mps2, level_arcsec'),
    ({**REQUIRED, 'gamma_deg': 45}, r'gamma_deg must be a float \(deg\), got 45 \(write 45.0\)'),
    ({**REQUIRED, 'gamma_deg': 95.0}, r'gamma_deg=95.0 is outside \[1, 89\] deg'),
    ({**REQUIRED, 'g_local_mps2': math.nan}, r'g_local_mps2 must be finite, got nan'),
    ({**REQUIRED, 'plan': 'spiral'}, r'plan must be one of thesis, time_symmetric'),
    ({**REQUIRED, 'drift': 'yes'}, r"drift must be true or false, got 'yes'"),
    ({**REQUIRED, 'min_windows': 2.5}, r'min_windows must be an integer, got 2.5'),
    ({**REQUIRED, 'level_arcsec': [0, 0]}, r'level_arcsec must be a list of floats'),
    ({**REQUIRED, 'plan_step_deg': 20.0}, r'plan parameters: half_range_deg=45 is not a whole'),
    ({**REQUIRED, 'dwel_s': 20.0}, r'unknown parameter\(s\) dwel_s'),
    ({**REQUIRED, 'chi_mode': 'fixed'}, r"not set: chi_arcsec \(chi_mode is 'fixed'\)"),
    ({**REQUIRED, 'noise_floor_ug': -0.5}, r'noise_floor_ug=-0.5 is outside \[0, 1000\] ug'),
])
def test_bad_values_are_refused_naming_the_parameter(params, match):
    with pytest.raises(StandConfigError, match=match):
        StandConfig.from_values(params)


def test_unknown_key_in_the_node_section_is_refused_with_the_file_name():
    with pytest.raises(StandConfigError, match=r'parameter text: unknown parameter\(s\) dwel_s '
                       r"in the 'bacal_estimator' section"):
        load_parameter_file(text({**REQUIRED, 'dwel_s': 1.0}))


@pytest.mark.parametrize('content,match', [
    ('a: [1,\n', r'parameter text: not valid YAML'),
    ('- 1\n- 2\n', r'a ROS 2 parameter file is a mapping of node names'),
    ('other_node:\n  ros__parameters: {x: 1}\n', r"no 'bacal_estimator' or '/\*\*' section"),
    ('bacal_estimator:\n  dwell_s: 1.0\n', r"section 'bacal_estimator' must hold a "
     r'ros__parameters mapping'),
])
def test_malformed_files_are_refused(content, match):
    with pytest.raises(StandConfigError, match=match):
        load_parameter_file(content)


def test_a_missing_file_is_named(tmp_path):
    with pytest.raises(StandConfigError, match=r'nope.yaml: no such parameter file'):
        load_parameter_file(tmp_path / 'nope.yaml')
