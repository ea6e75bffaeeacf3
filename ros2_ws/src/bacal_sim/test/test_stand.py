"""Table motion, the simulated operator and the assembled stand (no ptys, no ROS)."""

import math

import numpy as np
import numpy.testing as npt
import pytest

from bacal_accel.frame1 import FrameDecoder
from bacal_core.geometry import exp_so3
from bacal_core.model import predict
from bacal_core.parameters import PARAMETER_NAMES
from bacal_core.run.config import load_parameter_file
from bacal_core.units import ARCSEC, G0, UG
from bacal_sim.physics import truth_parameters, truth_stand
from bacal_sim.scenario import parse_scenario
from bacal_sim.stand import SimClock, VirtualStand
from bacal_sim.table import MotionProfile


@pytest.mark.parametrize('p0,v0,target', [(0.0, 0.0, 30.0), (0.0, 0.0, 0.5), (10.0, 0.0, -45.0),
                                          (0.0, 8.0, -20.0), (0.0, 8.0, 3.0), (5.0, -3.0, 5.0)])
def test_motion_profile_respects_limits_and_stops_on_target(p0, v0, target):
    rate, accel = 10.0, 5.0
    prof = MotionProfile.to_target(2.0, p0, v0, target, rate, accel)
    t = np.linspace(2.0, prof.t_end + 1.0, 20001)
    pos, vel = prof.state(t)
    assert pos[-1] == pytest.approx(target, abs=1e-9) and vel[-1] == 0.0
    assert np.max(np.abs(vel)) <= max(rate, abs(v0)) + 1e-9
    dt = t[1] - t[0]
    assert np.max(np.abs(np.diff(vel))) <= accel * dt * (1 + 1e-6) + 1e-12
    npt.assert_allclose(np.diff(pos) / dt, 0.5 * (vel[1:] + vel[:-1]), atol=accel * dt)
    assert pos[0] == pytest.approx(p0) and vel[0] == pytest.approx(v0)


def test_rate_validation():
    with pytest.raises(ValueError, match=r'rate and accel must be > 0, got 0.0, 1.0'):
        MotionProfile.to_target(0.0, 0.0, 0.0, 1.0, 0.0, 1.0)


def test_sim_clock():
    clock = SimClock(30.0, wall_start=100.0, epoch_s=1000.0)
    assert clock.sim_time(101.5) == pytest.approx(45.0)
    assert clock.sim_time(99.0) == 0.0
    assert clock.stamp(102.0) == pytest.approx(1060.0)
    assert clock.wall_time(60.0) == pytest.approx(102.0)
    with pytest.raises(ValueError, match=r'speed must be a positive number, got 0'):
        SimClock(0, 0.0)


def _run(stand, t_end, step=0.25):
    faces = []
    t = stand.t
    while t < t_end:
        t = min(t_end, t + step)
        faces += [(t, f) for f in stand.advance(t)]
    return faces


def test_operator_mounts_face_1_then_turns_with_overshoot_and_correction(short_data,
                                                                         make_quiet):
    data = make_quiet(short_data)
    data['operator']['final_error_arcsec'] = 2.0
    stand = VirtualStand(parse_scenario(data), seed=5)
    stand.start()
    faces = _run(stand, 10.0)
    assert faces == [(5.0, 1)] and stand.face == 1
    assert stand.on_next_angle(10.0, math.radians(45.0))
    assert not stand.on_next_angle(10.0, math.radians(45.0))  # a repeat changes nothing
    readings = []
    for k in range(1, 200):
        stand.advance(10.0 + 0.05 * k)
        readings.append(stand.table.reading(stand.t)[0])
    peak = max(readings)
    assert peak == pytest.approx(45.0 + 0.4, abs=1e-6)  # the overshoot
    assert not stand.table.moving(stand.t)
    final = readings[-1]
    assert abs(final - 45.0) * 3600 < 4 * 2.0 and final != 45.0
    assert not stand.on_next_angle(stand.t, math.nan)
    assert not stand.on_next_angle(stand.t, math.radians(359.8))  # + 0.4 overshoot: too far
    assert stand.operator.rejected_targets == [pytest.approx(359.8)]


def test_operator_remounts_and_leaves_a_motorised_table_alone(short_data, make_quiet):
    data = make_quiet(short_data)
    data['table']['kind'] = 'motorised'
    stand = VirtualStand(parse_scenario(data), seed=1)
    stand.start()
    _run(stand, 6.0)
    assert not stand.on_next_angle(6.0, 0.5)
    assert not stand.on_face_request(6.0, 1)
    assert stand.on_face_request(6.0, 2)
    faces = _run(stand, 100.0)
    assert faces == [(7.0, 0), (67.0, 2)]  # reaction 1 s, re-mount 60 s
    assert stand.face == 2 and [s['face'] for s in stand.setups] == [1, 2]
    assert not stand.on_face_request(100.0, 0)


def test_face_2_output_uses_the_face_2_geometry(short_data, make_quiet):
    scenario = parse_scenario(make_quiet(short_data))
    stand = VirtualStand(scenario, seed=1)
    stand.start()
    stand.advance(6.0)
    stand.on_face_request(6.0, 2)
    stand.advance(80.0)
    stand.accel_bytes()
    stand.advance(90.0)
    frames = [r.frame for r in FrameDecoder().feed(stand.accel_bytes())]
    y = np.array([f.counts for f in frames]) * scenario.accel.lsb_mps2
    want = predict([0.0], 2, truth_parameters(scenario), truth_stand(scenario))[0] * G0
    npt.assert_allclose(y, np.tile(want, (len(frames), 1)), atol=1e-7)
    other = predict([0.0], 1, truth_parameters(scenario), truth_stand(scenario))[0] * G0
    assert np.max(np.abs(want - other)) > 1e-4


@pytest.mark.parametrize('power,jumps', [('kept', 0), ('cycled', 1)])
def test_power_mode_decides_bias_continuity(short_data, make_quiet, power, jumps):
    data = make_quiet(short_data)
    data['operator']['power'] = power
    data['noise']['turn_on_ug'] = [50.0, 50.0, 50.0]
    scenario = parse_scenario(data)
    stand = VirtualStand(scenario, seed=9)
    stand.start()
    stand.advance(6.0)
    stand.on_face_request(6.0, 2)
    stand.advance(120.0)
    decoder = FrameDecoder()
    decoder.feed(stand.accel_bytes())
    assert decoder.stats.seq_jumps == jumps
    offsets = np.array(stand.setups[1]['turn_on_offset_ug'])
    if power == 'kept':
        npt.assert_array_equal(offsets, 0.0)
        assert stand.stand_parameters()['chi_mode'] == 'estimate'
    else:
        assert np.all(np.abs(offsets) > 0.0)
        params = stand.stand_parameters()
        assert (params['chi_mode'], params['chi_arcsec']) == ('fixed', 6.0)
        assert load_parameter_file(stand.stand_parameter_file()) == params
        bias_now = stand.bias.offset([120.0])[0] / UG
        npt.assert_allclose(bias_now, offsets, atol=1e-9)
        jumps = [stand.truth().parameters[f'jump2_b_{c}'] for c in 'xyz']
        npt.assert_allclose(jumps, offsets, rtol=1e-12)  # face 1 kept the scenario bias


def test_turn_kicks_the_settling_transient(short_data, make_quiet):
    data = make_quiet(short_data)
    data['transient'].update(tau_s=20.0, delta_b_ss_ug=[3.0, -2.0, 4.0])
    data['operator'].update(overshoot_deg=0.0)
    stand = VirtualStand(parse_scenario(data), seed=1)
    stand.start()
    stand.advance(200.0)  # the mount transient has died out
    stand.on_next_angle(200.0, math.radians(30.0))
    stand.advance(260.0)
    (t_end, _), = [(k.t, k.value) for k in stand.bias.kicks[-1:]]
    t = t_end + np.array([0.0, 20.0, 40.0])
    npt.assert_allclose(stand.bias.transient_at(t),
                        -np.outer(np.exp(-(t - t_end) / 20.0), [3.0, -2.0, 4.0]) * UG,
                        rtol=1e-6, atol=1e-3 * UG)


def test_truth_document_holds_the_24_parameters_and_the_stand(short_data):
    scenario = parse_scenario(short_data)
    stand = VirtualStand(scenario, seed=4)
    stand.start()
    stand.advance(10.0)
    doc = stand.truth().to_dict()
    assert list(doc['parameters']) == [*PARAMETER_NAMES, 'd_x', 'd_y', 'd_z']
    assert doc['parameters']['d_z'] == {'value': 0.4, 'unit': 'ug/h'}
    assert doc['parameters']['b_x'] == {'value': 450.0, 'unit': 'ug'}
    assert doc['parameters']['chi']['unit'] == 'arcsec'
    npt.assert_allclose(doc['alignment']['C_stand_block'],
                        truth_parameters(scenario).C_stand_block, rtol=0, atol=0)
    npt.assert_allclose(exp_so3(np.array(doc['alignment']['rotvec_arcsec']) * ARCSEC),
                        truth_parameters(scenario).C_stand_block, atol=1e-12)
    assert doc['stand']['level_arcsec'] == [0.3, -0.4]
    assert doc['known']['delta_arcsec'] == 25.3
    assert doc['errors']['setups'][0]['face'] == 1
    assert doc['plan']['angles_deg'][-1] == pytest.approx(225.0)
    assert doc['seed'] == 4


def test_same_seed_same_bytes_whatever_the_tick(short_data):
    scenario = parse_scenario(short_data)
    streams = []
    for step in (0.1, 0.37):
        stand = VirtualStand(scenario, seed=12)
        stand.start()
        _run(stand, 20.0, step)
        streams.append(stand.accel_bytes())
    assert streams[0] == streams[1]


def test_advance_before_start_is_refused(short_data):
    with pytest.raises(RuntimeError, match=r'advance\(\) before start\(\)'):
        VirtualStand(parse_scenario(short_data), seed=0).advance(1.0)


def test_polling_the_table_does_not_change_a_seeded_run(short_data):
    scenario = parse_scenario(short_data)
    runs = []
    for polls in (0, 7):
        stand = VirtualStand(scenario, seed=12)
        stand.start()
        _run(stand, 8.0)
        stand.on_next_angle(8.0, math.radians(15.0))
        t = 8.0
        while t < 40.0:
            t += 0.5
            stand.advance(t)
            for _ in range(polls):
                stand.turntable_io(b'MEAS?\n', t)
        runs.append((stand.accel_bytes(), stand.table.indicated(t)))
    assert runs[0] == runs[1]


DISPLAY = {'read_s': 4.0, 'resolution_arcsec': 0.4, 'tolerance_arcsec': 2.0, 'misread': [2],
           'misread_arcsec': 12.0}


def test_at_a_display_only_table_the_operator_types_what_it_shows_when_asked(short_data):
    from bacal_turntable.display import parse_reading
    data = dict(short_data)
    data['operator'] = {**data['operator'], 'display': DISPLAY}
    stand = VirtualStand(parse_scenario(data), seed=3)
    stand.start()
    assert stand.on_run_state(0.5, 'waiting_for_data')
    _run(stand, 10.0)
    assert [t for t, _ in stand.typed] == [4.5]  # read_s after the run asked
    assert stand.on_next_angle(10.0, math.radians(-45.0))
    assert not stand.on_run_state(10.0, 'moving')  # no longer asked: the re-read is dropped
    _run(stand, 120.0)
    set_at, shown = stand.typed[1]
    assert len(stand.typed) == 2 and set_at > 10.0 and not stand.table.moving(set_at)
    assert abs(shown + 45.0) * 3600 < 20.0
    assert (shown * 3600 / 0.4) == pytest.approx(round(shown * 3600 / 0.4), abs=1e-6)
    for n, misread in ((1, 0.0), (2, 12.0), (3, 0.0)):  # the second second-reading is wrong
        assert stand.on_run_state(stand.t, 'waiting_for_reading')
        _run(stand, stand.t + 5.0)
        assert stand.typed[-1][1] == pytest.approx(shown + misread / 3600, abs=0.41 / 3600)
        stand.on_run_state(stand.t, 'averaging')
    lines = stand.typed_buffer.decode().splitlines()
    assert len(lines) == len(stand.typed) == 5
    assert [parse_reading(line) for line in lines] == pytest.approx(
        [v for _, v in stand.typed], abs=0.05 / 3600)


def test_a_display_scenario_writes_the_dialect_and_the_tolerance_into_the_stand_file(
        short_data, tmp_path):
    import yaml
    data = dict(short_data)
    data['operator'] = {**data['operator'], 'display': DISPLAY}
    stand = VirtualStand(parse_scenario(data), seed=3)
    text = stand.stand_parameter_file()
    assert load_parameter_file(text)['second_reading_tolerance_arcsec'] == 2.0
    assert yaml.safe_load(text)['turntable_driver'] == {
        'ros__parameters': {'protocol': 'bacal-display/1'}}
    assert 'turntable_driver' not in VirtualStand(parse_scenario(short_data), 3) \
        .stand_parameter_file()


def test_the_display_section_is_checked_key_by_key(short_data):
    from bacal_sim.scenario import ScenarioError
    data = dict(short_data)
    data['operator'] = {**data['operator'], 'display': {**DISPLAY, 'misread': [0]}}
    with pytest.raises(ScenarioError, match=r'operator\.display\.misread: expected a list'):
        parse_scenario(data)
    data['operator']['display'] = {k: v for k, v in DISPLAY.items() if k != 'misread_arcsec'}
    with pytest.raises(ScenarioError, match=r'operator\.display\.misread_arcsec: missing'):
        parse_scenario(data)
