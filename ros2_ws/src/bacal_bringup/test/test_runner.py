"""Tests of the hardware runner: level prompts (pure) and a run against the virtual stand."""

import os
import re
import signal
import subprocess
import time

import pytest
import yaml

from bacal_bringup.runner import ask_level, parse_level
from bacal_core.recording.reader import Bag


def test_level_readings_accept_decimal_commas():
    assert parse_level(' 0,35 ') == pytest.approx(0.35)
    assert parse_level('-1.5') == -1.5


def test_level_reading_must_be_a_number():
    with pytest.raises(ValueError, match=r"'abc' is not a number of arcseconds"):
        parse_level('abc')


def test_level_reading_must_be_plausible():
    with pytest.raises(ValueError, match=r'5000 arcsec is not a level reading'):
        parse_level('5000')


def test_ask_level_repeats_until_valid(capsys):
    answers = iter(['', 'nan', '0.2'])
    prompts = []

    def ask(prompt: str) -> str:
        prompts.append(prompt)
        return next(answers)

    assert ask_level(2, ask) == 0.2
    assert prompts == ['Level reading of face 3 with the block on face 2, λ2 in arcsec: '] * 3
    assert capsys.readouterr().out.count('try again') == 2


@pytest.mark.ros
def test_a_port_that_cannot_be_opened_ends_the_run_with_one_line(tmp_path, executable, ros_env):
    config = tmp_path / 'stand.yaml'
    config.write_text(yaml.safe_dump({'bacal_estimator': {'ros__parameters': {
        'delta_arcsec': 25.0, 'g_local_mps2': 9.8192, 'level_arcsec': [0.0, 0.0]}}}))
    result = subprocess.run([str(executable('bacal_bringup', 'run')), '--config', str(config),
                             '--turntable-port', str(tmp_path / 'no_such_tty'), '--accel-port',
                             str(tmp_path / 'no_such_tty_either'), '--output',
                             str(tmp_path / 'run'), '--link-timeout', '5'],
                            env=ros_env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 1, result.stderr
    # both drivers keep retrying their ports; the run names the first without data and why
    assert re.match(r'run: /(turntable|accel)_driver published no data within 5 s: '
                    r'link .*no_such_tty', result.stderr), result.stderr
    assert result.stderr.count('\n') == 1 and 'Traceback' not in result.stderr


@pytest.mark.ros
def test_run_asks_for_the_level_sets_it_and_keeps_the_recording_on_ctrl_c(
        tmp_path, processes, executable, ros_env, wait_for):
    tty = tmp_path / 'tty'
    stand = tmp_path / 'stand.yaml'
    processes.start('virtual_stand', [str(executable('bacal_sim', 'virtual_stand')),
                                      '--scenario', 'short', '--speed', '5', '--tty-dir',
                                      str(tty), '--params-out', str(stand)])
    wait_for(lambda: stand.is_file() and (tty / 'accel').exists(), 60, what='the virtual stand')
    out = tmp_path / 'run'
    printed = tmp_path / 'run.stdout'
    with open(printed, 'w') as sink:
        run = subprocess.Popen([str(executable('bacal_bringup', 'run')), '--config', str(stand),
                                '--turntable-port', str(tty / 'turntable'), '--accel-port',
                                str(tty / 'accel'), '--output', str(out)],
                               env=ros_env, stdin=subprocess.PIPE, stdout=sink,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        wait_for(lambda: 'Mount the block on face 1' in printed.read_text(), 90,
                 what='the mount prompt')
        run.stdin.write('\nfive\n0.25\n')
        run.stdin.flush()
        wait_for(lambda: 'face 1 published' in printed.read_text(), 60, what='face 1')
        text = printed.read_text()
        assert 'turntable_driver: active' in text and 'accel_driver: active' in text
        assert "'five' is not a number of arcseconds; try again" in text
        assert 'level_arcsec set to [0.25, 0.0] on /bacal_estimator' in text
        time.sleep(2)
        os.kill(run.pid, signal.SIGINT)
        _, stderr = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
    assert run.returncode == 130, stderr
    assert 'run: interrupted; every process stopped, the recording is kept' in stderr
    assert (out / 'recording' / 'metadata.yaml').is_file()
    with Bag(out / 'recording') as bag:
        faces = [m.data for _, _, m in bag.messages(['/bacal/run/face'])]
        assert bag.metadata['stand_params_file'] == str(stand.resolve())
    assert 1 in faces, faces
