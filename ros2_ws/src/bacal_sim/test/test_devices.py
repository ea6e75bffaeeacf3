"""Device emulators over real pseudo-terminals, at the byte level."""

import os
import time

import numpy as np
import pytest
import serial

from bacal_accel.frame1 import FRAME_SIZE, FrameDecoder
from bacal_sim.scenario import parse_scenario
from bacal_sim.stand import VirtualStand
from bacal_turntable.scpi import parse_measurement


def _stand(data, tmp_path, seed=7):
    stand = VirtualStand(parse_scenario(data), seed=seed, tty_dir=tmp_path)
    stand.start()
    return stand


class Driver:
    """The driver's end of the turntable pty, pumping the emulator between write and read."""

    def __init__(self, stand, path):
        self.stand = stand
        self.port = serial.Serial(str(path), timeout=0.5)

    def ask(self, line: bytes, t: float) -> bytes:
        self.port.write(line)
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            self.stand.advance(t)
            self.stand.service_turntable(t)
            if self.port.in_waiting:
                break
            time.sleep(0.002)
        return self.port.readline()


@pytest.fixture
def manual(short_data, make_quiet, tmp_path):
    stand = _stand(make_quiet(short_data), tmp_path)
    driver = Driver(stand, tmp_path / 'turntable')
    yield stand, driver
    driver.port.close()
    stand.close()


@pytest.fixture
def motorised(short_data, make_quiet, tmp_path):
    data = make_quiet(short_data)
    data['table']['kind'] = 'motorised'
    stand = _stand(data, tmp_path)
    driver = Driver(stand, tmp_path / 'turntable')
    yield stand, driver
    driver.port.close()
    stand.close()


def test_symlinks_point_at_raw_ptys(manual, tmp_path):
    for name in ('turntable', 'accel'):
        link = tmp_path / name
        assert link.is_symlink() and os.readlink(link).startswith('/dev/pts/')


def test_identity_reset_measure_status_on_a_manual_table(manual):
    stand, drv = manual
    assert drv.ask(b'*IDN?\n', 1.0) == b'BACAL-SIM,UM1-C-VIRTUAL,SN0001,1.0\n'
    assert drv.ask(b'*RST\r\n', 1.0) == b'OK\n'
    assert drv.ask(b'MEAS?\n', 1.0) == b'+0.00000000,+0.00000000,0\n'
    assert drv.ask(b'meas:angl?\n', 1.0) == b'+0.00000000\n'
    assert drv.ask(b'STAT?\n', 1.0) == b'0\n'
    assert drv.ask(b'STOP\n', 1.0) == b'OK\n'
    assert drv.ask(b'SYST:ERR?\n', 1.0) == b'0,"No error"\n'


def test_errors_are_replied_and_queued(manual):
    stand, drv = manual
    assert drv.ask(b'MOVE 10\n', 1.0) == b'ERR -221,"Settings conflict; MOVE on a manual table"\n'
    assert drv.ask(b'FOO?\n', 1.0) == b'ERR -113,"Undefined header; FOO?"\n'
    assert drv.ask(b'MOVE ten\n', 1.0).startswith(b'ERR -100,"Command error; MOVE angle')
    assert drv.ask(b'MOVE 400\n', 1.0).startswith(b'ERR -222,"Data out of range')
    assert drv.ask(b'X' * 300 + b'\n', 1.0).startswith(b'ERR -350,"Queue overflow')
    codes = [drv.ask(b'SYST:ERR?\n', 1.0).split(b',')[0] for _ in range(6)]
    assert codes == [b'-221', b'-113', b'-100', b'-222', b'-350', b'0']
    assert drv.ask(b'*IDN?\n', 1.0).startswith(b'BACAL-SIM')  # the link is still in step
    assert stand.turntable.error_replies == 5


def test_rst_clears_the_error_queue(manual):
    _, drv = manual
    drv.ask(b'FOO\n', 1.0)
    assert drv.ask(b'*RST\n', 1.0) == b'OK\n'
    assert drv.ask(b'SYST:ERR?\n', 1.0) == b'0,"No error"\n'


def test_motorised_move_reports_motion_and_arrives(motorised):
    stand, drv = motorised
    assert drv.ask(b'STAT?\n', 1.0) == b'10\n'  # motorised + remote
    assert drv.ask(b'MOVE +30.0\n', 1.0) == b'OK\n'
    mid = parse_measurement(drv.ask(b'MEAS?\n', 3.0).rstrip(b'\n'))
    assert mid.status.moving and mid.velocity_deg_s == pytest.approx(10.0)  # at the rate limit
    assert 0.0 < mid.angle_deg < 30.0
    end = parse_measurement(drv.ask(b'MEAS?\n', 10.0).rstrip(b'\n'))
    assert not end.status.moving and end.velocity_deg_s == 0.0
    assert end.angle_deg == pytest.approx(30.0, abs=1e-8)
    assert drv.ask(b'MOVE -45\n', 10.0) == b'OK\n'
    assert drv.ask(b'STOP\n', 11.0) == b'OK\n'
    stopped = parse_measurement(drv.ask(b'MEAS?\n', 20.0).rstrip(b'\n'))
    assert not stopped.status.moving and -45.0 < stopped.angle_deg < 30.0


def _read_all(port: serial.Serial, stand: VirtualStand, t_end: float, step: float = 0.5):
    data = bytearray()
    t = 0.0
    while t < t_end:
        t = min(t_end, t + step)
        stand.advance(t)
        data += port.read(port.in_waiting or 1) if port.in_waiting else b''
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        chunk = port.read(port.in_waiting or 1)
        if not chunk:
            break
        data += chunk
    return bytes(data)


def test_accel_stream_decodes_without_errors_at_the_configured_rate(short_data, make_quiet,
                                                                    tmp_path):
    stand = _stand(make_quiet(short_data), tmp_path)
    port = serial.Serial(str(tmp_path / 'accel'), timeout=0.05)
    try:
        data = _read_all(port, stand, 20.0)
    finally:
        port.close()
        stand.close()
    decoder = FrameDecoder()
    frames = [r.frame for r in decoder.feed(data)]
    stats = decoder.stats
    assert (stats.frames_corrupt, stats.frames_dropped, stats.bytes_discarded,
            stats.seq_jumps) == (0, 0, 0, 0)
    assert len(frames) == 20 * 100 + 1 == stats.frames_ok
    assert [f.seq for f in frames[:3]] == [0, 1, 2]
    ticks = np.diff([f.tick_us for f in frames])
    assert set(ticks.tolist()) == {10_000}
    assert all(f.temperature_c == pytest.approx(45.0) for f in frames)
    warm = [bool(f.status & 0x08) for f in frames]
    assert all(warm[:2000]) and not any(warm[2001:])  # warm-up of 20 s after power-on


def test_accel_faults_show_up_as_counted_decoder_errors(short_data, make_quiet, tmp_path):
    data = make_quiet(short_data)
    data['faults'] = [{'kind': 'corrupt_bytes', 'at_s': 2.0, 'device': 'accel', 'count': 3},
                      {'kind': 'drop_frames', 'at_s': 5.0, 'device': 'accel', 'count': 7}]
    stand = _stand(data, tmp_path)
    port = serial.Serial(str(tmp_path / 'accel'), timeout=0.05)
    try:
        raw = _read_all(port, stand, 10.0)
    finally:
        port.close()
        stand.close()
    decoder = FrameDecoder()
    decoder.feed(raw)
    s = decoder.stats
    assert s.frames_corrupt == 3
    assert s.frames_dropped == 3 + 7 and s.seq_gaps == 2
    assert s.bytes_discarded == 3 * FRAME_SIZE and s.resyncs == 1
    assert s.frames_ok == 1001 - 10
    counters = stand.counters()
    assert counters['frames_corrupted_fault'] == 3 and counters['frames_dropped_fault'] == 7


def test_link_drop_hangs_up_and_reopens_at_the_same_path(short_data, make_quiet, tmp_path):
    data = make_quiet(short_data)
    data['faults'] = [{'kind': 'link_drop', 'at_s': 3.0, 'device': 'accel', 'duration_s': 2.0}]
    stand = _stand(data, tmp_path)
    first = os.readlink(tmp_path / 'accel')
    port = serial.Serial(str(tmp_path / 'accel'), timeout=0.05)
    before = _read_all(port, stand, 2.9)
    stand.advance(3.5)
    assert not (tmp_path / 'accel').exists()
    with pytest.raises(serial.SerialException):
        for _ in range(3):
            port.read(100)
    port.close()
    stand.advance(5.0)
    assert (tmp_path / 'accel').is_symlink()
    again = serial.Serial(str(tmp_path / 'accel'), timeout=0.05)
    try:
        t_reopen = stand.t
        chunk = bytearray()
        for k in range(1, 5):
            stand.advance(t_reopen + k * 0.5)
            chunk += again.read(again.in_waiting or 1)
    finally:
        again.close()
        stand.close()
    assert len(FrameDecoder().feed(before)) == 291
    decoder = FrameDecoder()
    frames = decoder.feed(bytes(chunk))
    assert frames and frames[0].frame.tick_us > 5_000_000  # the block kept running
    assert decoder.stats.frames_corrupt == 0
    assert stand.counters()['frames_lost_link'] == 200
    assert stand.ports['accel'].opens == 2 and first.startswith('/dev/pts/')


def test_turntable_corrupt_replies_and_bump(short_data, make_quiet, tmp_path):
    data = make_quiet(short_data)
    data['faults'] = [
        {'kind': 'corrupt_bytes', 'at_s': 2.0, 'device': 'turntable', 'count': 2},
        {'kind': 'bump', 'at_s': 4.0, 'device': 'turntable', 'duration_s': 0.5,
         'amplitude_arcsec': 20.0, 'residual_arcsec': 3.0}]
    stand = _stand(data, tmp_path)
    drv = Driver(stand, tmp_path / 'turntable')
    try:
        assert drv.ask(b'MEAS:ANGL?\n', 1.0) == b'+0.00000000\n'
        bad = [drv.ask(b'MEAS:ANGL?\n', 2.5) for _ in range(2)]
        assert all(b[0] & 0x80 for b in bad)
        assert drv.ask(b'MEAS:ANGL?\n', 2.6) == b'+0.00000000\n'
        ringing = [float(drv.ask(b'MEAS:ANGL?\n', 4.0 + k * 0.05)) * 3600 for k in range(20)]
        assert max(abs(r) for r in ringing) > 5.0
        assert parse_measurement(drv.ask(b'MEAS?\n', 4.1).rstrip(b'\n')).status.moving
        settled = float(drv.ask(b'MEAS:ANGL?\n', 20.0)) * 3600
        assert settled == pytest.approx(3.0, abs=1e-3)
    finally:
        drv.port.close()
        stand.close()


def test_turntable_link_drop_forgets_a_half_line(short_data, make_quiet, tmp_path):
    data = make_quiet(short_data)
    data['faults'] = [{'kind': 'link_drop', 'at_s': 2.0, 'device': 'turntable',
                       'duration_s': 1.0}]
    stand = _stand(data, tmp_path)
    drv = Driver(stand, tmp_path / 'turntable')
    try:
        assert drv.ask(b'*IDN?\n', 1.0).startswith(b'BACAL-SIM')
        drv.port.write(b'MEAS')  # cut off by the hang-up
        stand.advance(1.5)
        stand.service_turntable(1.5)
        stand.advance(2.5)
        assert not (tmp_path / 'turntable').exists() and not stand.link_up('turntable')
        drv.port.close()
        stand.advance(3.5)
        assert stand.link_up('turntable')
        drv = Driver(stand, tmp_path / 'turntable')
        assert drv.ask(b'STAT?\n', 3.5) == b'0\n'
    finally:
        drv.port.close()
        stand.close()


def test_a_hung_block_sends_nothing_with_the_port_open(short_data, make_quiet, tmp_path):
    data = make_quiet(short_data)
    data['faults'] = [{'kind': 'hang', 'at_s': 3.0, 'device': 'accel', 'duration_s': 2.0}]
    stand = _stand(data, tmp_path)
    port = serial.Serial(str(tmp_path / 'accel'), timeout=0.05)
    try:
        before = _read_all(port, stand, 3.0)
        stand.advance(4.5)
        assert (tmp_path / 'accel').is_symlink() and stand.ports['accel'].opens == 1
        assert port.read(100) == b''  # open, no error, nothing
        after = _read_all(port, stand, 6.0)
    finally:
        port.close()
        stand.close()
    assert len(FrameDecoder().feed(before)) == 301  # frames 0..300, up to the hang at 3 s
    decoder = FrameDecoder()
    frames = decoder.feed(after)
    assert frames[0].frame.seq == 501  # the block ran on: the frames of the hang are missing
    assert decoder.stats.frames_corrupt == 0 and len(frames) == 100
    assert stand.counters()['frames_lost_hang'] == 200


def test_a_hung_table_answers_nothing_until_it_comes_back(short_data, make_quiet, tmp_path):
    data = make_quiet(short_data)
    data['faults'] = [{'kind': 'hang', 'at_s': 2.0, 'device': 'turntable', 'duration_s': 1.0}]
    stand = _stand(data, tmp_path)
    drv = Driver(stand, tmp_path / 'turntable')
    drv.port.timeout = 0.1
    try:
        assert drv.ask(b'STAT?\n', 1.0) == b'0\n'
        assert drv.ask(b'STAT?\n', 2.5) == b''
        assert (tmp_path / 'turntable').is_symlink() and stand.ports['turntable'].opens == 1
        assert drv.ask(b'*IDN?\n', 3.5).startswith(b'BACAL-SIM')
    finally:
        drv.port.close()
        stand.close()
    assert stand.counters()['turntable_commands_unanswered'] == 1
    phases = [(e['kind'], e['phase']) for e in stand.fault_log]
    assert phases == [('hang', 'start'), ('hang', 'end')]


def test_faults_armed_by_an_averaging_phase_start_from_it(short_data, make_quiet, tmp_path):
    data = make_quiet(short_data)
    data['faults'] = [{'kind': 'drop_frames', 'at_s': 1.5, 'device': 'accel', 'count': 4,
                       'averaging': 2}]
    stand = VirtualStand(parse_scenario(data), seed=3)
    stand.start()
    for t, state in [(1.0, 'settling'), (2.0, 'averaging'), (3.0, 'averaging'),
                     (4.0, 'moving'), (6.0, 'averaging')]:
        stand.on_run_state(t, state)
        stand.advance(t)
    assert stand.fault_log == []  # the second averaging phase began at 6 s
    stand.advance(7.49)
    assert stand.fault_log == []
    stand.advance(8.0)
    assert stand.fault_log == [{'kind': 'drop_frames', 'device': 'accel', 'at_s': 7.5,
                                'phase': 'start'}]
    assert stand.counters()['frames_dropped_fault'] == 4
    assert stand.truth().sections['fault_log'] == stand.fault_log
