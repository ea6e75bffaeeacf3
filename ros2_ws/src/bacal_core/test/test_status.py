"""The /bacal/run/status schema: what the run logic makes is what the readers parse."""

import math

import pytest
import yaml

from bacal_core.run.status import RunStatus, StatusError


def status_text(**changes) -> str:
    raw = {'state': 'averaging', 'time': 1234.5, 'face': 1, 'face_request': 1,
           'plan': 'thesis', 'positions_done': {1: 5, 2: 0}, 'positions_total': {1: 14, 2: 14},
           'current_angle_deg': 30.0, 'next_angle_deg': 45.0, 'dwell_countdown_s': 75.2,
           'eta_s': 5800.0, 'dwells_accepted': 5, 'dwells_rejected': 0, 'warnings': {}}
    raw.update(changes)
    return yaml.safe_dump(raw)


def test_parse_reads_the_run_logic_keys():
    s = RunStatus.parse(status_text())
    assert (s.positions_done, s.positions_total) == (5, 28)
    assert s.state == 'averaging' and s.face == 1 and s.eta_s == 5800.0
    assert s.plan == 'thesis' and s.extra == {}


def test_a_status_round_trips_through_its_yaml_with_the_node_fields():
    s = RunStatus.parse(status_text(last_dwell={'index': 4, 'face': 1, 'accepted': False,
                                                'reason': 'table moved'}))
    node = RunStatus(**{**s.__dict__, 'estimates': 1, 'level_arcsec': [0.5, -0.2],
                        'error': 'estimate failed'})
    again = RunStatus.parse(node.to_yaml())
    assert again == node
    assert list(yaml.safe_load(node.to_yaml()))[-3:] == ['estimates', 'level_arcsec', 'error']
    assert 'error' not in yaml.safe_load(s.to_yaml())


def test_unknown_keys_are_kept_in_extra():
    s = RunStatus.parse(status_text(operator='ada'))
    assert s.extra == {'operator': 'ada'}
    assert yaml.safe_load(s.to_yaml())['operator'] == 'ada'
    assert math.isclose(s.time, 1234.5)


def test_rejects_a_status_without_required_keys():
    with pytest.raises(StatusError, match=r'status: missing positions_done, positions_total'):
        RunStatus.parse('state: moving\nface: 1\n')


def test_rejects_an_unknown_face():
    with pytest.raises(StatusError, match=r'face: expected 0, 1 or 2, got 3'):
        RunStatus.parse(status_text(face=3))


def test_rejects_a_negative_count():
    with pytest.raises(StatusError, match=r'positions_done\[1\]: expected a count >= 0, got -1'):
        RunStatus.parse(status_text(positions_done={1: -1, 2: 0}))


def test_rejects_a_non_numeric_eta():
    with pytest.raises(StatusError, match=r"eta_s: expected a number or null, got 'soon'"):
        RunStatus.parse(status_text(eta_s='soon'))


def test_rejects_text_that_is_not_a_mapping():
    with pytest.raises(StatusError, match=r'status: expected a mapping, got str'):
        RunStatus.parse('just text')
