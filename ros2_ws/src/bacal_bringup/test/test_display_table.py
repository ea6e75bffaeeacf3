"""``./bacal run`` at a display-only table: the stand file's choice, the prompts, the pty."""

import os
from pathlib import Path
import re
import signal
import subprocess
import time

import pytest
import yaml

from bacal_bringup.display_table import (ask_reading, display_tolerance, DisplayTableError,
                                         ReadingPort, ReadingPrompts, turntable_protocol)
from bacal_core.run.status import RunStatus
from bacal_turntable.display import format_reading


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


PROMPTS = (r'Type the reading the table display shows now \(degrees, or degrees minutes '
           r'seconds\): ',
           r'Mount the block on face \d, level face 3 with the bubble level, then press Enter: ',
           r'Level reading of face 3 with the block on face \d, λ\d in arcsec: ',
           r'Turn the table to ([-+][0-9.]+)°; when it is set, type the reading the display '
           r'shows: ',
           r'Averaging at ([-+][0-9.]+)° is over: type the reading the display shows now: ')


def dms(degrees: float) -> str:
    return format_reading(degrees).decode().strip()


@pytest.mark.ros
def test_run_asks_for_both_readings_and_repeats_a_dwell_whose_readings_disagree(
        tmp_path, processes, executable, ros_env, wait_for):
    """The test is the operator at the terminal; the virtual stand only sends the block data."""
    scenario = yaml.safe_load((Path(__file__).resolve().parents[2] / 'bacal_sim' / 'scenarios'
                               / 'short.yaml').read_text())
    scenario['operator']['mount_s'] = 1e6  # the stand's own operator never mounts the block
    (tmp_path / 'scenario.yaml').write_text(yaml.safe_dump(scenario))
    tty_dir, sim_stand = tmp_path / 'tty', tmp_path / 'sim_stand.yaml'
    processes.start('virtual_stand', [str(executable('bacal_sim', 'virtual_stand')),
                                      '--scenario', str(tmp_path / 'scenario.yaml'), '--speed',
                                      '5', '--tty-dir', str(tty_dir), '--params-out',
                                      str(sim_stand)])
    wait_for(lambda: sim_stand.is_file() and (tty_dir / 'accel').exists(), 60,
             what='the virtual stand')
    data = yaml.safe_load(sim_stand.read_text())
    data['bacal_estimator']['ros__parameters'].update(
        settle_s=1.0, dwell_s=6.0, min_windows=10, second_reading_tolerance_arcsec=2.0)
    data['turntable_driver'] = {'ros__parameters': {'protocol': 'bacal-display/1'}}
    stand = tmp_path / 'stand.yaml'
    stand.write_text(yaml.safe_dump(data))
    out, printed = tmp_path / 'run', tmp_path / 'run.stdout'
    with open(printed, 'w') as sink:
        run = subprocess.Popen([str(executable('bacal_bringup', 'run')), '--config', str(stand),
                                '--accel-port', str(tty_dir / 'accel'), '--output', str(out)],
                               env=ros_env, stdin=subprocess.PIPE, stdout=sink,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    answered, second_readings = 0, 0
    try:
        deadline = time.monotonic() + 150
        while 'Turn the table to -15.0000°' not in printed.read_text():
            assert time.monotonic() < deadline and run.poll() is None, printed.read_text()
            text = printed.read_text()
            asked = list(re.finditer('|'.join(PROMPTS), text))
            if len(asked) > answered:
                prompt = asked[answered]
                if prompt.group(0).startswith('Averaging at'):
                    second_readings += 1
                    off = 10.0 if second_readings == 1 else 0.0  # the first one is misread
                    answer = dms(float(prompt.group(2)) + off / 3600)
                elif prompt.group(0).startswith('Turn the table'):
                    answer = dms(float(prompt.group(1)))
                else:
                    answer = '' if prompt.group(0).startswith('Mount') else '0.0'
                run.stdin.write(answer + '\n')
                run.stdin.flush()
                answered += 1
            time.sleep(0.2)
        text = printed.read_text()
        assert 'display-only table: the readings typed here go to' in text
        assert 'warning: dwells rejected on the second reading: 1' in text
        assert second_readings == 2
        os.kill(run.pid, signal.SIGINT)
        _, stderr = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
    assert run.returncode == 130, stderr
    assert (out / 'recording' / 'metadata.yaml').is_file()
    assert not (out / 'operator-tty').is_symlink()
