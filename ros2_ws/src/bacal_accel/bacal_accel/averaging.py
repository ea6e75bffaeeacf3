"""Window averaging of the block outputs: the mean and an honest covariance of the mean.

A window holds ``n`` consecutive device samples ``y_i`` (3-vectors). Its mean is
``ybar = sum(y_i) / n``. The covariance of ``ybar`` has to be estimated from the same samples,
and how depends on what is assumed about the noise:

``'white'``
    ``S / n`` with ``S`` the sample covariance (``ddof=1``). Exact in expectation for white
    (uncorrelated) samples, ``n - 1`` degrees of freedom; it *underestimates* the covariance
    of the mean when successive samples are positively correlated (filtered electronics,
    1/f noise): by the factor ``1 + 2 sum_k rho_k`` for a correlation ``rho_k`` at lag ``k``.
``'batch_means'`` (the default of the driver)
    Split the window into ``b`` contiguous batches, take the batch means ``m_j`` and estimate
    ``cov(ybar) = cov(m_j, ddof=1) / b``. Batches much longer than the noise correlation time
    make the batch means almost independent, so the estimate stays consistent for correlated
    noise, at the price of only ``b - 1`` degrees of freedom (a noisier estimate). For white
    noise it is unbiased too.

The driver defaults to batch means because the noise of real block electronics is rarely white
at the sample rate and an underestimated covariance would make the estimator overconfident;
the white estimate is offered for known-white devices (more degrees of freedom per window).

:class:`WindowAccumulator` cuts the decoded frame stream into windows of a fixed sample count
and decides which may be published: a window that contains a sequence discontinuity or a frame
with a rejected status bit is dropped and counted, never published as if it were clean.
"""

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from bacal_accel.codec import check_scale, Received, Status

COVARIANCE_METHODS: tuple[str, ...] = ('white', 'batch_means')
DEFAULT_REJECT_MASK = int(Status.OVER_RANGE_X | Status.OVER_RANGE_Y | Status.OVER_RANGE_Z
                          | Status.TEMPERATURE_NOT_SETTLED | Status.SELF_TEST_FAULT)


def _as_samples(samples: npt.ArrayLike) -> np.ndarray:
    arr = np.asarray(samples, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f'samples must have shape (n, 3), got {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise ValueError('samples must be finite, got NaN or inf')
    return arr


def covariance_of_mean_white(samples: npt.ArrayLike) -> np.ndarray:
    """Estimate the covariance of the window mean assuming white samples.

    Parameters
    ----------
    samples : array_like, shape (n, 3)
        Samples of one window, any unit ``u``; ``n >= 2``.

    Returns
    -------
    ndarray, shape (3, 3)
        ``S / n`` in ``u**2``, ``S`` the sample covariance with ``ddof=1``.
    """
    arr = _as_samples(samples)
    n = arr.shape[0]
    if n < 2:
        raise ValueError(f'samples must hold at least 2 rows for a covariance, got {n}')
    return np.cov(arr, rowvar=False, ddof=1) / n


def covariance_of_mean_batch_means(samples: npt.ArrayLike, n_batches: int) -> np.ndarray:
    """Estimate the covariance of the window mean by the method of batch means.

    Parameters
    ----------
    samples : array_like, shape (n, 3)
        Samples of one window, any unit ``u``.
    n_batches : int
        Number ``b`` of contiguous batches, ``2 <= b <= n``. The batches partition the window
        (sizes differ by at most one sample when ``b`` does not divide ``n``).

    Returns
    -------
    ndarray, shape (3, 3)
        ``cov(batch means, ddof=1) / b`` in ``u**2``.
    """
    arr = _as_samples(samples)
    n = arr.shape[0]
    if isinstance(n_batches, bool) or not isinstance(n_batches, (int, np.integer)):
        raise ValueError(f'n_batches must be an int, got {n_batches!r}')
    if not 2 <= n_batches <= n:
        raise ValueError(f'n_batches={n_batches} must be between 2 and the sample count {n}')
    means = np.array([b.mean(axis=0) for b in np.array_split(arr, n_batches)])
    return np.cov(means, rowvar=False, ddof=1) / n_batches


@dataclass(frozen=True)
class WindowMean:
    """Mean of one window and the covariance of that mean.

    Attributes
    ----------
    mean : ndarray, shape (3,)
        Mean output, unit ``u`` of the samples.
    cov : ndarray, shape (3, 3)
        Covariance of ``mean``, ``u**2``.
    n : int
        Samples averaged.
    """

    mean: np.ndarray
    cov: np.ndarray
    n: int


def window_mean(samples: npt.ArrayLike, method: str = 'batch_means',
                n_batches: int = 10) -> WindowMean:
    """Average one window and estimate the covariance of its mean.

    Parameters
    ----------
    samples : array_like, shape (n, 3)
        Samples of one window, any unit ``u``.
    method : {'white', 'batch_means'}
        Covariance estimate (see the module documentation).
    n_batches : int
        Batches for ``'batch_means'``; ignored for ``'white'``.

    Returns
    -------
    WindowMean
        Mean (3,) in ``u`` and covariance of the mean (3, 3) in ``u**2``.
    """
    arr = _as_samples(samples)
    if method == 'white':
        cov = covariance_of_mean_white(arr)
    elif method == 'batch_means':
        cov = covariance_of_mean_batch_means(arr, n_batches)
    else:
        raise ValueError(f'method must be one of {COVARIANCE_METHODS}, got {method!r}')
    return WindowMean(arr.mean(axis=0), cov, arr.shape[0])


@dataclass(frozen=True)
class Window:
    """A clean window ready to publish.

    Attributes
    ----------
    mean_mps2 : ndarray, shape (3,)
        Mean output x, y, z at the nominal scale, m/s².
    cov_mps2 : ndarray, shape (3, 3)
        Covariance of ``mean_mps2``, (m/s²)².
    n : int
        Frames averaged.
    first_seq, last_seq : int
        Sequence counters of the first and the last frame.
    last_tick_us : int
        Device tick of the last frame, µs.
    temperature_c : float
        Mean block temperature over the window, degC.
    """

    mean_mps2: np.ndarray
    cov_mps2: np.ndarray
    n: int
    first_seq: int
    last_seq: int
    last_tick_us: int
    temperature_c: float


@dataclass
class WindowStats:
    """Counters of a :class:`WindowAccumulator`.

    ``windows_dropped_gap`` counts windows abandoned at a sequence discontinuity (gap or jump);
    the next window starts with the first frame after it. ``windows_dropped_status`` counts
    full windows not published because a frame in them had a rejected status bit.
    ``status_bits`` counts the frames that carried each status bit (by bit name).
    """

    windows_ok: int = 0
    windows_dropped_gap: int = 0
    windows_dropped_status: int = 0
    status_bits: dict[str, int] = field(
        default_factory=lambda: {str(s.name).lower(): 0 for s in Status})


class WindowAccumulator:
    """Cut the decoded frame stream into windows of ``n_samples`` frames and average them.

    Parameters
    ----------
    n_samples : int
        Frames per window (>= 2; ``window_s * sample_rate_hz`` in the driver).
    scale_mps2_per_lsb : float
        Nominal scale from device LSB to m/s² (> 0).
    reject_status_mask : int
        Status bits (0..255) that make a window unpublishable.
    method : {'white', 'batch_means'}
        Covariance of the mean estimate.
    n_batches : int
        Batches for ``'batch_means'`` (2..n_samples).
    """

    def __init__(self, n_samples: int, scale_mps2_per_lsb: float,
                 reject_status_mask: int = DEFAULT_REJECT_MASK, method: str = 'batch_means',
                 n_batches: int = 10) -> None:
        if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)):
            raise ValueError(f'n_samples must be an int, got {n_samples!r}')
        if n_samples < 2:
            raise ValueError(f'n_samples={n_samples} must be at least 2')
        if method not in COVARIANCE_METHODS:
            raise ValueError(f'method must be one of {COVARIANCE_METHODS}, got {method!r}')
        if method == 'batch_means' and not 2 <= n_batches <= n_samples:
            raise ValueError(
                f'n_batches={n_batches} must be between 2 and n_samples={n_samples}')
        if not 0 <= reject_status_mask <= 0xFF:
            raise ValueError(f'reject_status_mask={reject_status_mask} is outside 0..255')
        self.n_samples = int(n_samples)
        self.scale = check_scale(scale_mps2_per_lsb)
        self.reject_status_mask = int(reject_status_mask)
        self.method = method
        self.n_batches = int(n_batches)
        self.stats = WindowStats()
        self._counts = np.zeros((self.n_samples, 3), dtype=np.int64)
        self._temperature_c = np.zeros(self.n_samples)
        self._bits = [(int(s), str(s.name).lower()) for s in Status]
        self._restart()

    def _restart(self) -> None:
        self._fill = 0
        self._status = 0
        self._first_seq = 0

    @property
    def filled(self) -> int:
        """Frames in the window being accumulated."""
        return self._fill

    def abandon(self) -> None:
        """Drop the partial window (the link was lost); count it if it held frames."""
        if self._fill:
            self.stats.windows_dropped_gap += 1
        self._restart()

    def add(self, received: Received) -> Window | None:
        """Add one decoded frame; return the window it completes if that window is clean.

        Parameters
        ----------
        received : Received
            A frame from the dialect's :class:`bacal_accel.codec.StreamDecoder`.

        Returns
        -------
        Window or None
            The completed clean window, or None (window not complete, or dropped and counted).
        """
        frame = received.frame
        if not received.continuous:
            self.abandon()
        status = frame.status
        if status:
            counts = self.stats.status_bits
            for bit, name in self._bits:
                if status & bit:
                    counts[name] += 1
        i = self._fill
        if i == 0:
            self._first_seq = frame.seq
        self._counts[i] = frame.counts
        self._temperature_c[i] = frame.temperature_c
        self._status |= status
        self._fill = i + 1
        if self._fill < self.n_samples:
            return None
        rejected = self._status & self.reject_status_mask
        first_seq = self._first_seq
        self._restart()
        if rejected:
            self.stats.windows_dropped_status += 1
            return None
        self.stats.windows_ok += 1
        samples = self._counts.astype(float)
        wm = window_mean(samples, self.method, self.n_batches)
        return Window(mean_mps2=wm.mean * self.scale, cov_mps2=wm.cov * self.scale ** 2,
                      n=self.n_samples, first_seq=first_seq, last_seq=frame.seq,
                      last_tick_us=frame.tick_us,
                      temperature_c=float(self._temperature_c.mean()))
