"""Tests of window averaging: exact structure, seeded statistics, window policy."""

import numpy as np
import numpy.testing as npt
import pytest

from bacal_accel.averaging import (covariance_of_mean_batch_means, covariance_of_mean_white,
                                   DEFAULT_REJECT_MASK, window_mean, WindowAccumulator)
from bacal_accel.codec import Frame, Received, Status
from bacal_accel.frame1 import encode_frame, FrameDecoder

SIGMA = np.array([[4.0, 1.2, -0.8],
                  [1.2, 2.0, 0.3],
                  [-0.8, 0.3, 1.0]])


def test_white_is_sample_covariance_over_n():
    x = np.array([[1.0, 2.0, 3.0], [3.0, 2.0, 1.0], [2.0, 5.0, 2.0], [2.0, -1.0, 2.0]])
    wm = window_mean(x, 'white')
    npt.assert_allclose(wm.mean, [2.0, 2.0, 2.0])
    d = x - wm.mean
    npt.assert_allclose(wm.cov, d.T @ d / 3 / 4)
    assert wm.n == 4


def test_batch_means_is_covariance_of_batch_means_over_b():
    x = np.arange(24, dtype=float).reshape(8, 3) ** 1.5
    m = x.reshape(4, 2, 3).mean(axis=1)
    d = m - m.mean(axis=0)
    npt.assert_allclose(covariance_of_mean_batch_means(x, 4), d.T @ d / 3 / 4)
    npt.assert_allclose(window_mean(x, 'batch_means', 4).mean, x.mean(axis=0))


def test_batch_means_partitions_an_uneven_window():
    x = np.random.default_rng(1).normal(size=(10, 3))
    m = np.array([x[0:4].mean(0), x[4:7].mean(0), x[7:10].mean(0)])
    npt.assert_allclose(covariance_of_mean_batch_means(x, 3), np.cov(m, rowvar=False) / 3)


@pytest.mark.parametrize('call, match', [
    (lambda: window_mean(np.zeros((5, 2))), r'samples must have shape \(n, 3\), got \(5, 2\)'),
    (lambda: window_mean([[0, 0, np.nan], [0, 0, 0]]), 'samples must be finite'),
    (lambda: covariance_of_mean_white(np.zeros((1, 3))), '2 rows for a covariance, got 1'),
    (lambda: covariance_of_mean_batch_means(np.zeros((5, 3)), 6),
     'n_batches=6 must be between 2 and the sample count 5'),
    (lambda: covariance_of_mean_batch_means(np.zeros((5, 3)), 2.0), 'n_batches must be an int'),
    (lambda: window_mean(np.zeros((5, 3)), 'median'), "method must be one of .* got 'median'"),
    (lambda: WindowAccumulator(1, 1e-7), 'n_samples=1 must be at least 2'),
    (lambda: WindowAccumulator(10, -1.0), 'scale_mps2_per_lsb must be positive'),
    (lambda: WindowAccumulator(10, 1e-7, n_batches=11), 'n_batches=11 must be between 2'),
    (lambda: WindowAccumulator(10, 1e-7, reject_status_mask=256), 'reject_status_mask=256'),
    (lambda: WindowAccumulator(10, 1e-7, method='ar1'), 'method must be one of'),
])
def test_validation_names_the_argument(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def white_windows(rng, n_windows, n):
    chol = np.linalg.cholesky(SIGMA)
    return rng.normal(size=(n_windows, n, 3)) @ chol.T


def ar1_windows(rng, n_windows, n, rho):
    e = white_windows(rng, n_windows, n) * np.sqrt(1 - rho ** 2)
    x = np.empty_like(e)
    x[:, 0] = white_windows(rng, n_windows, 1)[:, 0]
    for i in range(1, n):
        x[:, i] = rho * x[:, i - 1] + e[:, i]
    return x


@pytest.mark.parametrize('method', ['white', 'batch_means'])
def test_white_noise_statistics(method):
    rng = np.random.default_rng(20261212)
    n_windows, n = 2000, 100
    truth = np.array([0.5, -2.0, 9.8])
    data = truth + white_windows(rng, n_windows, n)
    results = [window_mean(w, method, 10) for w in data]
    means = np.array([r.mean for r in results])
    covs = np.array([r.cov for r in results])
    true_cov = SIGMA / n
    # the grand mean is within 4 sigma of the truth
    se = np.sqrt(np.diag(true_cov) / n_windows)
    assert np.all(np.abs(means.mean(axis=0) - truth) < 4 * se)
    # chi2 of the window means against the true covariance: mean 3, sd sqrt(6 / N)
    z = means - truth
    chi2 = np.einsum('ij,jk,ik->i', z, np.linalg.inv(true_cov), z)
    assert abs(chi2.mean() - 3.0) < 4 * np.sqrt(6.0 / n_windows)
    # the estimated covariances are unbiased: their average matches the true one
    dof = n - 1 if method == 'white' else 9
    rel_se = np.sqrt(2.0 / dof / n_windows)
    npt.assert_allclose(np.diag(covs.mean(axis=0)) / np.diag(true_cov), 1.0, atol=5 * rel_se)
    npt.assert_allclose(covs.mean(axis=0), true_cov, atol=5 * rel_se * np.max(true_cov))


def test_correlated_noise_white_underestimates_batch_means_does_not():
    rng = np.random.default_rng(7)
    n_windows, n, rho = 400, 2000, 0.8
    data = ar1_windows(rng, n_windows, n, rho)
    empirical = np.var(data.mean(axis=1), axis=0, ddof=1)
    white = np.mean([np.diag(covariance_of_mean_white(w)) for w in data], axis=0)
    batch = np.mean([np.diag(covariance_of_mean_batch_means(w, 10)) for w in data], axis=0)
    inflation = (1 + rho) / (1 - rho)
    npt.assert_allclose(empirical / white, inflation, rtol=0.2)
    # batch means of 200 samples (correlation time ~ 9 samples) stay consistent
    npt.assert_allclose(batch / empirical, 1.0, atol=0.2)


# --- window policy -----------------------------------------------------------------------


def rec(seq, counts=(10, 20, 30), status=0, missing=0, jump=False):
    return Received(Frame(seq=seq, tick_us=seq * 10000, counts=counts, status=status,
                          temperature_c=20.0), missing, jump)


def feed(acc, items):
    return [w for w in (acc.add(r) for r in items) if w is not None]


def test_window_in_mps2_at_nominal_scale():
    acc = WindowAccumulator(4, 1e-7, method='white')
    frames = [rec(i, (98066500 + d, -d, 2 * d)) for i, d in enumerate([-3, -1, 1, 3])]
    (w,) = feed(acc, frames)
    npt.assert_allclose(w.mean_mps2, [9.80665, 0.0, 0.0], rtol=0, atol=1e-15)
    d = np.array([-3.0, -1.0, 1.0, 3.0])
    var = d.var(ddof=1) / 4 * 1e-14
    npt.assert_allclose(w.cov_mps2, var * np.array([[1, -1, 2], [-1, 1, -2], [2, -2, 4]]),
                        rtol=1e-12)
    assert (w.n, w.first_seq, w.last_seq, w.last_tick_us) == (4, 0, 3, 30000)
    assert w.temperature_c == pytest.approx(20.0)
    assert acc.stats.windows_ok == 1


def test_windows_are_consecutive_and_do_not_overlap():
    acc = WindowAccumulator(3, 1e-7, method='white')
    windows = feed(acc, [rec(i, (i, 0, 0)) for i in range(10)])
    assert [(w.first_seq, w.last_seq) for w in windows] == [(0, 2), (3, 5), (6, 8)]
    assert acc.filled == 1


def test_gap_abandons_the_window_and_restarts_at_the_frame_after_it():
    acc = WindowAccumulator(4, 1e-7, method='white')
    items = [rec(0), rec(1), rec(5, missing=3), rec(6), rec(7), rec(8), rec(9)]
    windows = feed(acc, items)
    assert [(w.first_seq, w.last_seq) for w in windows] == [(5, 8)]
    assert acc.stats.windows_dropped_gap == 1 and acc.stats.windows_ok == 1


def test_sequence_jump_abandons_the_window():
    acc = WindowAccumulator(3, 1e-7, method='white')
    windows = feed(acc, [rec(7), rec(8), rec(0, jump=True), rec(1), rec(2)])
    assert [(w.first_seq, w.last_seq) for w in windows] == [(0, 2)]
    assert acc.stats.windows_dropped_gap == 1


def test_gap_on_an_empty_window_drops_nothing():
    acc = WindowAccumulator(2, 1e-7, method='white')
    feed(acc, [rec(0), rec(1), rec(9, missing=7), rec(10)])
    assert acc.stats.windows_dropped_gap == 0 and acc.stats.windows_ok == 2


@pytest.mark.parametrize('bit', [Status.OVER_RANGE_X, Status.OVER_RANGE_Y, Status.OVER_RANGE_Z,
                                 Status.TEMPERATURE_NOT_SETTLED, Status.SELF_TEST_FAULT])
def test_status_bit_drops_the_window_and_is_counted(bit):
    acc = WindowAccumulator(3, 1e-7, method='white')
    windows = feed(acc, [rec(0), rec(1, status=int(bit)), rec(2), rec(3), rec(4), rec(5)])
    assert [(w.first_seq, w.last_seq) for w in windows] == [(3, 5)]
    assert acc.stats.windows_dropped_status == 1
    assert acc.stats.status_bits[str(bit.name).lower()] == 1
    assert sum(acc.stats.status_bits.values()) == 1


def test_status_bit_outside_the_reject_mask_is_counted_but_published():
    mask = DEFAULT_REJECT_MASK & ~int(Status.TEMPERATURE_NOT_SETTLED)
    acc = WindowAccumulator(2, 1e-7, reject_status_mask=mask, method='white')
    windows = feed(acc, [rec(0, status=8), rec(1, status=8)])
    assert len(windows) == 1
    assert acc.stats.status_bits['temperature_not_settled'] == 2


def test_abandon_counts_a_partial_window():
    acc = WindowAccumulator(3, 1e-7, method='white')
    feed(acc, [rec(0)])
    acc.abandon()
    acc.abandon()
    assert acc.stats.windows_dropped_gap == 1 and acc.filled == 0


def test_decoder_and_accumulator_together_across_seq_wrap():
    wire = b''.join(encode_frame(Frame(seq=(65530 + i) % 65536, tick_us=i, counts=(i, 0, 0)))
                    for i in range(12))
    acc = WindowAccumulator(4, 1.0, method='white')
    windows = feed(acc, FrameDecoder().feed(wire))
    npt.assert_allclose([w.mean_mps2[0] for w in windows], [1.5, 5.5, 9.5])
    assert [w.first_seq for w in windows] == [65530, 65534, 2]
