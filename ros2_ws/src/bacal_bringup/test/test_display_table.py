"""``./bacal run`` at a display-only table: the stand file's choice, the prompts, the pty."""

import os

import pytest
import yaml

from bacal_bringup.display_table import (ask_reading, display_tolerance, DisplayTableError,
                                         ReadingPort, ReadingPrompts, turntable_protocol)
from bacal_core.run.status import RunStatus


def stand_file(tmp_path, driver: dict | None, tolerance: float | None):
    estimator = {'delta_arcsec': 25.0, 'g_local_mps2': 9.8192, 'level_arcsec': [0.0, 0.0]}
    if tolerance is not None:
        estimator['second_reading_tolerance_arcsec'] = tolerance
    data = {'bacal_estimator': {'ros__parameters': estimator}}
    if driver is not None:
        data['turntable_driver'] = {'ros__parameters': driver}
    path = tmp_path / 'stand.yaml'
    path.write_text(yaml.safe_dump(data))
    return path, data


def test_the_turntable_protocol_is_read_from_the_driver_or_wildcard_section():
    assert turntable_protocol({'/**': {'ros__parameters': {'protocol': 'bacal-display/1'}}}) \
        == 'bacal-display/1'
    assert turntable_protocol({'/**': {'ros__parameters': {'protocol': 'x'}},
                               'turntable_driver': {'ros__parameters': {'protocol': 'y'}}}) == 'y'
    assert turntable_protocol({'bacal_estimator': {'ros__parameters': {}}}) is None
    assert turntable_protocol(['not', 'a', 'mapping']) is None


def test_a_display_table_needs_a_second_reading_tolerance(tmp_path):
    path, data = stand_file(tmp_path, {'protocol': 'bacal-display/1'}, 2.0)
    assert display_tolerance(path, data) == 2.0
    path, data = stand_file(tmp_path, {'protocol': 'bacal-display/1'}, None)
    with pytest.raises(DisplayTableError, match=r'the turntable protocol is bacal-display/1 but '
                                                r'second_reading_tolerance_arcsec is 0'):
        display_tolerance(path, data)
    path, data = stand_file(tmp_path, {'protocol': 'bacal-scpi/1'}, 2.0)
    assert display_tolerance(path, data) is None
    path, data = stand_file(tmp_path, None, None)
    assert display_tolerance(path, data) is None


def test_ask_reading_repeats_until_it_is_a_reading(capsys):
    answers = iter(['', '45 61 00', ' 45 00 12.4 '])
    assert ask_reading('? ', lambda prompt: next(answers)) == '45 00 12.4'
    assert capsys.readouterr().out.count('try again') == 2


def status(state: str, face: int = 1, nxt: float | None = -45.0, done: int = 0,
           here: float | None = 0.0) -> RunStatus:
    return RunStatus(state=state, face=face, face_request=face, done={1: 0, 2: 0},
                     total={1: 4, 2: 4}, next_angle_deg=nxt, current_angle_deg=here,
                     accepted=done, rejected=0)


def test_each_status_that_asks_for_a_reading_prompts_once():
    prompts = ReadingPrompts()
    assert prompts.prompt(status('moving'), face=0) is None  # not mounted yet
    text = prompts.prompt(status('moving'), face=1)
    assert text.startswith('Turn the table to -45.0000°; when it is set, type the reading')
    assert prompts.prompt(status('moving'), face=1) is None
    assert prompts.prompt(status('settling'), face=1) is None
    assert prompts.prompt(status('averaging'), face=1) is None
    text = prompts.prompt(status('waiting_for_reading', here=-45.0001), face=1)
    assert text.startswith('Averaging at -45.0001° is over: type the reading')
    assert prompts.prompt(status('waiting_for_reading', here=-45.0001), face=1) is None
    text = prompts.prompt(status('waiting_for_move', nxt=-15.0, done=1), face=1)
    assert text.startswith('Turn the table to -15.0000°')
    # a repeat at the same position after a rejected dwell asks for its second reading again
    prompts.prompt(status('averaging', done=1), face=1)
    assert prompts.prompt(status('waiting_for_reading', done=2), face=1) is not None


def test_the_reading_port_carries_each_reading_as_a_line(tmp_path):
    link = tmp_path / 'operator-tty'
    with ReadingPort(link) as port:
        fd = os.open(link, os.O_RDONLY | os.O_NOCTTY)
        try:
            port.send('-44 59 47.6')
            assert os.read(fd, 100) == b'-44 59 47.6\n'
        finally:
            os.close(fd)
    assert not link.exists() and not link.is_symlink()
