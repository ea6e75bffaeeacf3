"""The installed ``virtual_stand`` as a process, and the real drivers against it."""

import json
import math
import os
from pathlib import Path
import signal
import sys
import time

import numpy as np
import pytest
import yaml

from bacal_core.model import predict
from bacal_core.units import G0
from bacal_sim.physics import truth_parameters, truth_stand
from bacal_sim.scenario import parse_scenario

PROBE = Path(__file__).resolve().parent / 'topic_probe.py'
SCENARIOS = Path(__file__).resolve().parents[1] / 'scenarios'

pytestmark = pytest.mark.ros


def _probe(processes, seconds, *topics):
    result = processes.run('probe', [sys.executable, str(PROBE), str(seconds), *topics],
                           timeout=seconds + 30)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


def _start_stand(processes, executable, tmp_path, scenario, speed):
    proc = processes.start('virtual_stand', [
        str(executable('bacal_sim', 'virtual_stand')), '--scenario', str(scenario),
        '--speed', str(speed), '--tty-dir', str(tmp_path / 'tty'),
        '--truth-out', str(tmp_path / 'truth.yaml'), '--params-out', str(tmp_path / 'stand.yaml'),
        '--seed', '3'])
    return proc


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_the_clock_runs_ends_the_stand_cleanly(processes, executable, tmp_path,
                                                              wait_for, sig):
    # rclpy.init's handlers shut the context down while the simulation thread published
    # /clock; each try signals a fresh stand at another moment.
    for attempt in range(2):
        (tmp_path / 'truth.yaml').unlink(missing_ok=True)
        proc = _start_stand(processes, executable, tmp_path, SCENARIOS / 'short.yaml', 30.0)
        wait_for(lambda: (tmp_path / 'tty' / 'accel').is_symlink() or proc.poll() is not None,
                 timeout=30, what=f'attempt {attempt}: the accel pty')
        time.sleep(0.3 + 0.4 * attempt)
        os.killpg(proc.pid, sig)
        code = proc.wait(20)
        log = processes.log('virtual_stand')
        assert code == 0, f'attempt {attempt}: status {code}\n{log[-3000:]}'
        assert 'Traceback' not in log and 'FATAL' not in log, f'attempt {attempt}:\n{log}'
        truth = yaml.safe_load((tmp_path / 'truth.yaml').read_text())
        assert truth['format'] == 'bacal-truth/1'
        assert not (tmp_path / 'tty' / 'accel').exists()


def test_bad_scenario_is_one_clear_line(processes, executable, tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('format: bacal-scenario/1\nname: x\n')
    result = processes.run('virtual_stand', [str(executable('bacal_sim', 'virtual_stand')),
                                             '--scenario', str(bad), '--tty-dir',
                                             str(tmp_path / 'tty')], timeout=30)
    assert result.returncode == 2
    assert 'scenario.block: missing' in result.stderr and 'Traceback' not in result.stderr


def test_drivers_against_the_virtual_stand(processes, executable, tmp_path, wait_for):
    data = yaml.safe_load((SCENARIOS / 'short.yaml').read_text())
    data['table'].update(initial_angle_deg=30.0, e1_arcsec=0.0, e2_arcsec=0.0,
                         position_noise_arcsec=0.0)  # reading = true angle + white noise
    scenario_file = tmp_path / 'scenario.yaml'
    scenario_file.write_text(yaml.safe_dump(data))
    scenario = parse_scenario(data)
    proc = _start_stand(processes, executable, tmp_path, scenario_file, 10.0)
    tty = tmp_path / 'tty'
    wait_for(lambda: (tty / 'accel').is_symlink() or proc.poll() is not None, timeout=30,
             what='the ptys')
    common = ['--ros-args', '-p', 'use_sim_time:=true', '-p', 'autostart:=true']
    processes.start('turntable_driver', [str(executable('bacal_turntable', 'turntable_driver')),
                                         *common, '-p', f'port:={tty / "turntable"}'])
    processes.start('accel_driver', [str(executable('bacal_accel', 'accel_driver')),
                                     *common, '-p', f'port:={tty / "accel"}'])
    seen = _probe(processes, 8.0, 'angle', 'imu', 'clock')
    angles = np.array([r['position'][0] for r in seen['angle']])
    assert angles.size > 20, 'no angles from turntable_driver'
    # 30 deg with the 0.05 arcsec white reading noise, to the 1e-8 deg of the protocol.
    assert np.all(np.abs(np.degrees(angles) - 30.0) * 3600 < 5 * 0.05 + 0.1)
    imu = [r for r in seen['imu'] if r['stamp'] > seen['clock'][0]['t'] - 1e-3]
    late = [r for r in imu if r['stamp'] - 1.7e9 > 40.0]  # settled, warmed up
    assert len(late) >= 10, f'{len(imu)} windows, {len(late)} after 40 s'
    a = np.array([r['a'] for r in late])
    sigma = np.sqrt(np.array([[r['cov'][0], r['cov'][4], r['cov'][8]] for r in late]))
    truth = predict([math.radians(30.0)], 1, truth_parameters(scenario),
                    truth_stand(scenario))[0] * G0
    # Drift (0.4 ug/h) and the mount transient (tau 5 s) are far below the noise here.
    z = (a.mean(axis=0) - truth) / (sigma.mean(axis=0) / math.sqrt(len(late)))
    assert np.all(np.abs(z) < 5.0), z
    spread = a.std(axis=0, ddof=1) / sigma.mean(axis=0)
    assert np.all((spread > 0.5) & (spread < 2.0)), spread
    assert os.path.exists(tty / 'turntable')


def test_turntable_driver_moves_a_motorised_table(processes, executable, tmp_path, wait_for):
    data = yaml.safe_load((SCENARIOS / 'short.yaml').read_text())
    data['table'].update(kind='motorised', e1_arcsec=0.0, e2_arcsec=0.0,
                         position_noise_arcsec=0.0, reading_noise_arcsec=0.0)
    scenario_file = tmp_path / 'scenario.yaml'
    scenario_file.write_text(yaml.safe_dump(data))
    proc = _start_stand(processes, executable, tmp_path, scenario_file, 2.0)
    tty = tmp_path / 'tty'
    wait_for(lambda: (tty / 'turntable').is_symlink() or proc.poll() is not None, timeout=30,
             what='the turntable pty')
    processes.start('turntable_driver', [
        str(executable('bacal_turntable', 'turntable_driver')), '--ros-args',
        '-p', 'use_sim_time:=true', '-p', 'autostart:=true', '-p', f'port:={tty / "turntable"}'])
    target = math.radians(-90.0)  # 10 s of simulated motion, 5 s of wall time at speed 2
    seen = _probe(processes, 12.0, 'angle', f'target={target!r}')
    deg = np.degrees([r['position'][0] for r in seen['angle']])
    rate = np.degrees([r['velocity'][0] for r in seen['angle']])
    assert deg.size > 20 and np.max(np.abs(rate)) <= data['table']['max_rate_deg_s'] + 1e-6
    assert np.any(np.abs(rate) > 0.5 * data['table']['max_rate_deg_s'])  # it did move
    assert abs(deg[-1] - (-90.0)) <= 1e-8  # the reading at the protocol's resolution
