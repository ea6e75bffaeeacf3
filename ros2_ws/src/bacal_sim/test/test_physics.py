"""Truth physics: exact model when quiet, noise statistics, transients, table error, torsion."""

import math

import numpy as np
import numpy.testing as npt
import pytest

from bacal_accel.frame1 import FrameDecoder
from bacal_core.model import block_output, predict
from bacal_core.units import ARCSEC, G0, UG
from bacal_sim.physics import (BiasProcess, BlockNoise, BlockTruth, OUTPUT_AXES, torsion_output,
                               torsion_shape, truth_parameters, truth_stand)
from bacal_sim.scenario import NoiseConfig, parse_scenario, TorsionConfig
from bacal_sim.stand import VirtualStand
from bacal_sim.table import Table


def test_quiet_truth_is_the_estimator_model(quiet_scenario):
    truth = BlockTruth(quiet_scenario)
    phi = np.radians(np.linspace(-60.0, 240.0, 41))
    for face in (1, 2):
        npt.assert_array_equal(truth.output(phi, face),
                               predict(phi, face, truth_parameters(quiet_scenario),
                                       truth_stand(quiet_scenario)))


def test_quiet_frames_decode_to_the_model_within_one_lsb(quiet_scenario):
    stand = VirtualStand(quiet_scenario, seed=3)
    stand.start()
    stand.advance(30.0)
    received = FrameDecoder().feed(stand.accel_bytes())
    mounted = [r.frame for r in received if r.frame.tick_us >= 6e6]
    y = np.array([f.counts for f in mounted]) * quiet_scenario.accel.lsb_mps2
    phi = math.radians(quiet_scenario.table.initial_angle_deg)
    want = predict(np.full(len(mounted), phi), 1, truth_parameters(quiet_scenario),
                   truth_stand(quiet_scenario)) * G0
    npt.assert_allclose(y, want, rtol=0.0, atol=0.5 * quiet_scenario.accel.lsb_mps2 + 1e-12)


def _allan(x, n):
    means = x[: (x.shape[0] // n) * n].reshape(-1, n, x.shape[1]).mean(axis=1)
    return 0.5 * np.mean(np.diff(means, axis=0) ** 2, axis=0), means.shape[0]


def test_noise_allan_variance_is_white_density_plus_flicker_floor(quiet_scenario):
    noise_cfg = NoiseConfig(
        white_ug_rtsec=(10.0, 10.0, 10.0), flicker_ug=(0.5, 0.5, 0.5),
        flicker_band_s=(1.0, 2000.0), drift_ug_per_h=(0.0,) * 3, turn_on_ug=(0.0,) * 3)
    rate = 10.0
    noise = BlockNoise(noise_cfg, rate, np.random.default_rng(11))
    x = np.concatenate([noise.sample(100_000) for _ in range(10)]) / UG
    for T in (1.0, 10.0, 100.0):
        expected = 10.0 ** 2 / T + 0.5 ** 2
        avar, windows = _allan(x, int(T * rate))
        model = noise.allan_variance([T])[0] / UG ** 2
        npt.assert_allclose(model, expected, rtol=0.05)
        # Three channels pooled, ~2/M relative variance for M windows (4 sigma band).
        tolerance = 4.0 * math.sqrt(2.0 / (3 * windows)) + 0.05
        assert abs(avar.mean() / expected - 1.0) < tolerance, (T, avar, expected)


def test_flicker_floor_dominates_long_averages():
    cfg = NoiseConfig(white_ug_rtsec=(0.0,) * 3, flicker_ug=(0.5, 1.0, 2.0),
                      flicker_band_s=(1.0, 2000.0), drift_ug_per_h=(0.0,) * 3,
                      turn_on_ug=(0.0,) * 3)
    T = np.geomspace(1.0, 2000.0, 25)
    device = BlockNoise(cfg, 100.0, np.random.default_rng(5))
    floor = np.sqrt(device.allan_variance(T)) / UG / [0.5, 1.0, 2.0]
    assert np.all((floor > 0.97) & (floor < 1.01)), floor  # AVAR within -5 %/+2 %
    above = np.sqrt(device.allan_variance([200_000.0]))[0] / UG / [0.5, 1.0, 2.0]
    assert np.all(above < 0.5), above  # rolls off above the band
    noise = BlockNoise(cfg, 10.0, np.random.default_rng(5))
    x = noise.sample(400_000) / UG
    avar, windows = _allan(x, 2000)
    npt.assert_allclose(np.sqrt(avar), [0.5, 1.0, 2.0], rtol=4.0 * math.sqrt(0.5 / windows))


def test_noise_stream_is_seeded_and_independent_of_batching(quiet_scenario):
    cfg = NoiseConfig((10.0,) * 3, (0.5,) * 3, (1.0, 100.0), (0.0,) * 3, (0.0,) * 3)
    a = BlockNoise(cfg, 100.0, np.random.default_rng(1))
    b = BlockNoise(cfg, 100.0, np.random.default_rng(1))
    whole = a.sample(1000)
    npt.assert_allclose(np.concatenate([b.sample(n) for n in (1, 399, 250, 350)]), whole,
                        rtol=1e-12, atol=1e-18)
    assert np.std(whole) == pytest.approx(100e-6, rel=0.1)
    assert not np.array_equal(BlockNoise(cfg, 100.0, np.random.default_rng(2)).sample(10),
                              whole[:10])


def test_settling_transient_has_the_exponential_shape(quiet_scenario):
    cfg = quiet_scenario.transient.__class__(tau_s=60.0, delta_b_ss_ug=(3.0, -2.0, 4.0),
                                             reference_turn_deg=15.0)
    bias = BiasProcess(quiet_scenario.noise, cfg, np.random.default_rng(0))
    bias.kick(100.0, 30.0)
    t = 100.0 + np.array([0.0, 60.0, 120.0, 300.0])
    want = -np.outer(np.exp(-(t - 100.0) / 60.0), [3.0, -2.0, 4.0]) * UG
    npt.assert_allclose(bias.offset(t), want, rtol=1e-12, atol=1e-18)
    npt.assert_array_equal(bias.offset([99.0]), np.zeros((1, 3)))
    # Relative to just after the turn it rises as db_ss (1 - exp(-t/tau)).
    rise = bias.offset(t) - bias.offset([100.0])
    npt.assert_allclose(rise, np.outer(1.0 - np.exp(-(t - 100.0) / 60.0), [3.0, -2.0, 4.0])
                        * UG, rtol=1e-12, atol=1e-18)
    bias.kick(160.0, 7.5)  # a half-size turn on top of what is left
    left = -np.array([3.0, -2.0, 4.0]) * UG * (math.exp(-1.0) + 0.5)
    npt.assert_allclose(bias.offset([160.0])[0], left, rtol=1e-12)
    with pytest.raises(ValueError, match=r'kick at t=150.0 s is before the previous one'):
        bias.kick(150.0, 1.0)


def test_turn_on_offsets_are_drawn_after_the_first_power_on(quiet_scenario):
    cfg = NoiseConfig((0.0,) * 3, (0.0,) * 3, (1.0, 10.0), (3.6, 0.0, 0.0), (5.0, 5.0, 5.0))
    bias = BiasProcess(cfg, quiet_scenario.transient, np.random.default_rng(2))
    npt.assert_array_equal(bias.power_on(), np.zeros(3))
    npt.assert_allclose(bias.offset([3600.0])[0], [3.6 * UG, 0.0, 0.0], rtol=1e-12)
    draws = np.array([bias.power_on() for _ in range(400)]) / UG
    assert np.all(np.abs(draws.mean(axis=0)) < 4 * 5.0 / math.sqrt(400))
    npt.assert_allclose(draws.std(axis=0), 5.0, rtol=0.15)


def test_table_periodic_error_has_the_two_harmonics(quiet_scenario):
    cfg = quiet_scenario.table.__class__(**{**quiet_scenario.table.__dict__, 'e1_arcsec': 0.3,
                                            'alpha1_deg': 40.0, 'e2_arcsec': 0.2,
                                            'alpha2_deg': -70.0})
    table = Table(cfg, np.random.default_rng(0), np.random.default_rng(1))
    true = np.linspace(-180.0, 180.0, 73)
    err = table.periodic_error(true) * 3600.0
    phi = np.radians(true)
    design = np.column_stack([np.sin(phi), np.cos(phi), np.sin(2 * phi), np.cos(2 * phi),
                              np.ones_like(phi)])
    coef = np.linalg.lstsq(design, err, rcond=None)[0]
    assert math.hypot(coef[0], coef[1]) == pytest.approx(0.3, abs=1e-12)
    assert math.degrees(math.atan2(coef[1], coef[0])) == pytest.approx(40.0, abs=1e-9)
    assert math.hypot(coef[2], coef[3]) == pytest.approx(0.2, abs=1e-12)
    assert math.degrees(math.atan2(coef[3], coef[2])) == pytest.approx(-70.0, abs=1e-9)
    assert coef[4] == pytest.approx(0.0, abs=1e-12)


def test_table_reading_minus_truth_is_periodic_error_plus_stop_noise(quiet_scenario):
    cfg = quiet_scenario.table.__class__(**{**quiet_scenario.table.__dict__, 'e1_arcsec': 0.3,
                                            'alpha1_deg': 40.0, 'position_noise_arcsec': 0.2,
                                            'reading_noise_arcsec': 0.0, 'kind': 'motorised'})
    table = Table(cfg, np.random.default_rng(4), np.random.default_rng(5))
    residuals = []
    t = 0.0
    for k in range(300):
        target = -45.0 + (k % 7) * 15.0
        t = table.move_to(t, target, 10.0, 5.0) + 1.0
        reading, rate = table.reading(t)
        true = table.true_angle([t])[0][0]
        assert rate == 0.0 and reading == pytest.approx(target, abs=1e-9)
        residuals.append((reading - true - table.periodic_error(true)) * 3600.0)
    r = np.array(residuals)
    assert abs(r.mean()) < 4 * 0.2 / math.sqrt(r.size)
    assert r.std() == pytest.approx(0.2, rel=0.15)


def test_torsion_off_is_the_block_model_and_threshold_is_silent_on_the_stand(quiet_scenario):
    p = truth_parameters(quiet_scenario)
    stand = truth_stand(quiet_scenario)
    truth = BlockTruth(quiet_scenario)
    angles = np.concatenate([np.linspace(-45.0, 45.0, 7), np.linspace(135.0, 225.0, 7)])
    f = truth.specific_force(np.radians(angles), 2)
    off = TorsionConfig(False, 'quad', (3.0,) * 3, (10.0,) * 3, (10.0,) * 3, (2.0,) * 3)
    npt.assert_array_equal(torsion_output(f, p, off, stand.g_ratio), block_output(f, p))
    threshold = TorsionConfig(True, 'threshold', (0.0,) * 3, (10.0,) * 3, (10.0,) * 3,
                              (0.0,) * 3)
    npt.assert_allclose(torsion_output(f, p, threshold, stand.g_ratio), block_output(f, p),
                        rtol=0, atol=1e-18)


def test_torsion_eq_7_1_at_full_oa_load(quiet_scenario):
    p = truth_parameters(quiet_scenario)
    g = 1.0012
    cfg = TorsionConfig(True, 'quad', (3.0, -3.0, 3.0), (10.0, -10.0, 10.0),
                        (10.0, 10.0, -10.0), (2.0, -2.0, 2.0))
    f = np.array([[0.0, g, 0.0]])  # along OA of X and Z: s_x = s_z = 1, s_y = 0
    npt.assert_array_equal(torsion_shape(f @ OUTPUT_AXES.T / g, 'quad'), [[1.0, 0.0, 1.0]])
    base = block_output(f, p)[0]
    core = (base - p.b) / (1.0 + p.m)
    y = torsion_output(f, p, cfg, g)[0]
    for i in (0, 2):
        want = (p.b[i] + cfg.b1_ug[i] * UG + cfg.b2_ug[i] * UG
                + (1 + p.m[i] + cfg.s2_ppm[i] * 1e-6) * (core[i] + cfg.xi_arcsec[i] * ARCSEC * g))
        assert y[i] == pytest.approx(want, rel=1e-14)
    assert y[1] == pytest.approx(base[1], rel=1e-14)


def test_torsion_shapes():
    s = np.array([0.0, 0.5, math.sin(math.radians(45.0)), 0.9, -1.0])
    npt.assert_allclose(torsion_shape(s, 'quad'), s ** 2)
    npt.assert_allclose(torsion_shape(s, 'quartic'), s ** 4)
    npt.assert_allclose(torsion_shape(s, 'threshold')[:3], 0.0, atol=1e-15)
    assert torsion_shape(s, 'threshold')[-1] == pytest.approx(1.0)
    with pytest.raises(ValueError, match=r"shape must be quad, quartic or threshold, got 'cubic'"):
        torsion_shape(s, 'cubic')


def test_torsion_enabled_scenario_changes_the_output(short_data, make_quiet):
    data = make_quiet(short_data)
    data['torsion'].update(enabled=True, shape='quad')
    truth = BlockTruth(parse_scenario(data))
    phi = np.radians([30.0])
    assert np.max(np.abs(truth.output(phi, 1) - predict(phi, 1, truth.params, truth.stand))) \
        > 1e-6
