"""DeviceClock: stamps from the device tick, free of the read latency."""

import numpy as np
import pytest

from bacal_accel.frame1 import TICK_MODULO
from bacal_accel.stamping import DeviceClock

NS = 1_000_000_000
PERIOD_NS = 10_000_000  # 100 Hz


def _run(clock, measured_ns, read_ns, ticks, chunk=10):
    """Feed chunks of frames as a driver does; return the stamp of every frame read."""
    stamps = []
    for start in range(0, len(ticks), chunk):
        part = slice(start, start + chunk)
        clock.observe(int(ticks[part][-1]), int(read_ns[part][-1]))
        stamps.extend(clock.stamp_ns(int(t)) for t in ticks[part])
    return np.array(stamps, dtype=np.int64)


def _device(n, rate_ppm=0.0, start_us=0, offset_ns=5 * NS):
    """Return (true node time measured, device ticks) of n frames at 100 Hz."""
    measured = offset_ns + np.arange(n, dtype=np.int64) * PERIOD_NS
    ticks = (start_us + np.rint((measured - offset_ns) / 1000 * (1 + rate_ppm * 1e-6))
             ).astype(np.int64) % TICK_MODULO
    return measured, ticks


def test_a_backlog_does_not_delay_the_stamps():
    rng = np.random.default_rng(4)
    measured, ticks = _device(60_000)  # 10 min
    latency = rng.uniform(0.5e6, 3e6, measured.size).astype(np.int64)  # 0.5-3 ms
    latency[20_000:24_000] += np.linspace(0, 40 * NS, 4000).astype(np.int64)  # 40 s behind
    read = np.maximum.accumulate(measured + latency)
    stamps = _run(DeviceClock(200.0, TICK_MODULO), measured, read, ticks)
    error = stamps - measured
    # at read time the backlog would have stamped frames up to 40 s late
    assert (read - measured).max() > 39 * NS
    # reads stay behind for some 80 s (40 s to fall behind, 40 s to catch up): late by at most
    # the latency before (3 ms) + 200 ppm of the time behind
    behind = measured[read - measured > 3e6]
    assert 75 * NS < behind[-1] - behind[0] < 85 * NS
    bound = 3e6 + 200e-6 * (behind[-1] - behind[0] + NS)
    assert error.min() >= 0 and error.max() < bound, (error.max(), bound)
    # before it, within 1 ms of the best latency (0.5 ms): low reads come often enough that
    # the 200 ppm growth between them stays small
    assert np.abs(error[1000:20_000]).max() < 1.5e6


@pytest.mark.parametrize('rate_ppm', [-150.0, -20.0, 0.0, 20.0, 150.0])
def test_a_device_clock_off_rate_within_the_tolerance_is_followed(rate_ppm):
    measured, ticks = _device(3 * 360_000, rate_ppm)  # 3 h, past a tick wrap of 71.6 min
    read = measured + 1_000_000  # 1 ms latency
    stamps = _run(DeviceClock(200.0, TICK_MODULO), measured, read, ticks)
    assert ticks.min() == 0 and np.any(np.diff(ticks) < 0)  # wrapped
    error = stamps - measured
    assert np.abs(error).max() < 1.1e6, np.abs(error).max()  # the latency, and nothing more


def test_the_tick_restarting_at_zero_is_followed():
    measured, ticks = _device(20_000, start_us=3_000_000_000)
    ticks[10_000:] = (np.arange(10_000) * 10_000) % TICK_MODULO  # power cycle: tick from 0
    read = measured + 2_000_000
    stamps = _run(DeviceClock(200.0, TICK_MODULO), measured, read, ticks)
    error = stamps - measured
    assert np.abs(error[:10_000]).max() < 2.1e6
    assert np.abs(error[10_010:]).max() < 2.1e6


def test_the_first_read_sets_the_offset_and_reset_forgets_it():
    clock = DeviceClock(200.0, TICK_MODULO)
    assert not clock.started
    with pytest.raises(RuntimeError, match='no frame observed yet'):
        clock.stamp_ns(0)
    clock.observe(1_000_000, 9 * NS)
    assert clock.started and clock.stamp_ns(1_000_000) == 9 * NS
    assert clock.stamp_ns(990_000) == 9 * NS - PERIOD_NS
    clock.observe(2_000_000, 10 * NS + 500_000_000)  # read 0.5 s late
    assert clock.latency_ns == 500_000_000 - 200_000  # the offset grew by 200 ppm of 1 s
    clock.reset()
    assert not clock.started


@pytest.mark.parametrize('kwargs, match', [
    ({'tolerance_ppm': 0.0, 'tick_modulo': TICK_MODULO}, r'tolerance_ppm must be > 0, got 0.0'),
    ({'tolerance_ppm': float('nan'), 'tick_modulo': TICK_MODULO}, r'got nan'),
    ({'tolerance_ppm': 200.0, 'tick_modulo': 1}, r'tick_modulo must be >= 2, got 1')])
def test_bad_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DeviceClock(**kwargs)
