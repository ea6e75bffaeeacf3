"""Scenario files: the shipped ones load, and every kind of bad key is refused by name."""

import copy
from pathlib import Path

import pytest
import yaml

from bacal_core.parameters import PARAMETER_NAMES
from bacal_sim.scenario import load_scenario, parse_scenario, ScenarioError

SCENARIOS = Path(__file__).resolve().parents[1] / 'scenarios'


@pytest.mark.parametrize('name', ['default', 'short'])
def test_shipped_scenarios_load(name):
    scenario = load_scenario(SCENARIOS / f'{name}.yaml')
    assert scenario.name == name
    assert list(scenario.parameters) == list(PARAMETER_NAMES)
    assert scenario.plan is not None and scenario.plan.angles_deg()[0] == pytest.approx(-45.0)


def test_default_plan_is_the_thesis_plan():
    plan = load_scenario(SCENARIOS / 'default.yaml').plan
    assert plan is not None
    assert plan.angles_deg() == pytest.approx(
        [-45, -30, -15, 0, 15, 30, 45, 135, 150, 165, 180, 195, 210, 225])
    assert (plan.settle_s, plan.dwell_s) == (60.0, 200.0)


@pytest.mark.parametrize('name', ['default', 'short'])
def test_every_key_of_the_shipped_scenarios_is_commented(name):
    for line in (SCENARIOS / f'{name}.yaml').read_text().splitlines():
        if line.strip() and not line.lstrip().startswith('#') and ':' in line \
                and not line.rstrip().endswith(':'):
            assert '#' in line, f'uncommented key: {line}'


def _broken(data, path, value):
    out = copy.deepcopy(data)
    node = out
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return out


@pytest.mark.parametrize('path,value,match', [
    (('format',), 'bacal-scenario/2', r"scenario.format: expected 'bacal-scenario/1'"),
    (('block', 'parameters', 'k_zy'), KeyError, r'scenario.block.parameters.k_zy: missing'),
    (('block', 'parameters', 'k_zz'), 1.0,
     r"scenario.block.parameters: unknown key\(s\) \['k_zz'\]"),
    (('block', 'parameters', 'b_x'), 'big', r"b_x: expected a number, got 'big'"),
    (('stand', 'gamma_deg'), 90.0, r'gamma_deg: must be inside \(0, 90\), got 90.0'),
    (('stand', 'level_arcsec'), [0.1], r'level_arcsec: expected a list of 2 numbers'),
    (('noise', 'white_ug_rtsec'), [1.0, -1.0, 1.0], r'white_ug_rtsec\[1\]: must be >= 0'),
    (('noise', 'flicker_band_s'), [10.0, 1.0], r'flicker_band_s: must be increasing'),
    (('table', 'kind'), 'hydraulic', r"table.kind: 'hydraulic' is not one of"),
    (('table', 'identity'), ['A', 'B,C', 'D', 'E'], r'table.identity: expected 4 non-empty'),
    (('accel', 'rate_hz'), float('nan'), r'accel.rate_hz: must be finite'),
    (('accel', 'range_mps2'), 1000.0, r'range_mps2: 1000.0 does not fit int32'),
    (('operator', 'power'), 'maybe', r"operator.power: 'maybe' is not one of"),
    (('plan', 'half_range_deg'), 40.0, r'scenario.plan: half_range_deg=40 is not a whole number'),
    (('faults',), {'kind': 'bump'}, r'scenario.faults: expected a list'),
    (('faults',), [{'kind': 'melt', 'at_s': 1.0, 'device': 'accel'}],
     r"faults\[0\].kind: 'melt' is not one of"),
    (('faults',), [{'kind': 'drop_frames', 'at_s': 1.0, 'device': 'turntable', 'count': 2}],
     r'faults\[0\].device: drop_frames applies to accel'),
    (('faults',), [{'kind': 'corrupt_bytes', 'at_s': 1.0, 'device': 'accel', 'count': 2.5}],
     r'faults\[0\].count: expected an integer, got 2.5'),
    (('faults',), [{'kind': 'link_drop', 'at_s': 1.0, 'device': 'accel'}],
     r'faults\[0\].duration_s: missing'),
    (('faults',), [{'kind': 'bump', 'at_s': 1.0, 'device': 'accel', 'duration_s': 1.0,
                    'amplitude_arcsec': 1.0, 'residual_arcsec': 0.0}],
     r'faults\[0\].device: a bump hits the turntable'),
    (('faults',), [{'kind': 'hang', 'at_s': 1.0, 'device': 'turntable'}],
     r'faults\[0\].duration_s: missing'),
    (('faults',), [{'kind': 'hang', 'at_s': 1.0, 'device': 'accel', 'duration_s': 1.0,
                    'averaging': 0}], r'faults\[0\].averaging: must be >= 1, got 0'),
    (('faults',), [{'kind': 'hang', 'at_s': 1.0, 'device': 'accel', 'duration_s': 1.0,
                    'averaging': 1.5}], r'faults\[0\].averaging: expected an integer >= 1'),
    (('operator', 'extra'), 1.0, r"scenario.operator: unknown key\(s\) \['extra'\]"),
])
def test_bad_scenarios_are_refused_by_name(short_data, path, value, match):
    with pytest.raises(ScenarioError, match=match):
        parse_scenario(_broken(short_data, path, value))


def test_optional_sections_may_be_absent(short_data):
    for key in ('torsion', 'faults', 'plan'):
        del short_data[key]
    scenario = parse_scenario(short_data)
    assert not scenario.torsion.enabled and scenario.faults == () and scenario.plan is None


def test_faults_are_sorted_by_time(short_data):
    short_data['faults'] = [
        {'kind': 'drop_frames', 'at_s': 9.0, 'device': 'accel', 'count': 1},
        {'kind': 'link_drop', 'at_s': 2.0, 'device': 'turntable', 'duration_s': 1.0}]
    assert [f.at_s for f in parse_scenario(short_data).faults] == [2.0, 9.0]


def test_a_fault_may_count_its_time_from_an_averaging_phase(short_data):
    short_data['faults'] = [
        {'kind': 'hang', 'at_s': 4.0, 'device': 'accel', 'duration_s': 30.0, 'averaging': 3},
        {'kind': 'hang', 'at_s': 2.0, 'device': 'turntable', 'duration_s': 5.0}]
    late, early = sorted(parse_scenario(short_data).faults, key=lambda f: -f.averaging)
    assert (late.kind, late.averaging, late.at_s, late.duration_s) == ('hang', 3, 4.0, 30.0)
    assert (early.device, early.averaging) == ('turntable', 0)


def test_unreadable_and_invalid_files_name_the_file(tmp_path):
    with pytest.raises(ScenarioError, match=r'nowhere.yaml: no such scenario file'):
        load_scenario(tmp_path / 'nowhere.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('format: [unclosed\n')
    with pytest.raises(ScenarioError, match=r'bad.yaml: not valid YAML'):
        load_scenario(bad)
    bad.write_text(yaml.safe_dump({'format': 'bacal-scenario/1'}))
    with pytest.raises(ScenarioError, match=r'bad.yaml: scenario.name: missing'):
        load_scenario(bad)


def test_scenario_text_is_named_once():
    with pytest.raises(ScenarioError, match=r'^scenario text: scenario.format: missing$'):
        load_scenario('a: 1\nb: 2\n')
    with pytest.raises(ScenarioError, match=r'^scenario text: not valid YAML: '):
        load_scenario('a: [\nb: 2\n')
