"""Exponential backoff between attempts to reopen a lost port."""

import math


class Backoff:
    """Delays between reconnect attempts: ``initial_s``, doubling up to ``max_s``.

    Parameters
    ----------
    initial_s : float
        First delay, s (> 0).
    max_s : float
        Largest delay, s (>= ``initial_s``).
    factor : float
        Growth per failed attempt (>= 1).
    """

    def __init__(self, initial_s: float, max_s: float, factor: float = 2.0) -> None:
        if not 0.0 < initial_s < math.inf:
            raise ValueError(f'initial_s must be positive and finite, got {initial_s!r}')
        if not initial_s <= max_s < math.inf:
            raise ValueError(
                f'max_s={max_s!r} must be finite and at least initial_s={initial_s!r}')
        if not 1.0 <= factor < math.inf:
            raise ValueError(f'factor must be at least 1, got {factor!r}')
        self.initial_s = float(initial_s)
        self.max_s = float(max_s)
        self.factor = float(factor)
        self.attempts = 0
        self._delay = self.initial_s

    def next_delay(self) -> float:
        """Return the delay before the next attempt, s, and count the failed attempt."""
        delay = self._delay
        self._delay = min(self.max_s, delay * self.factor)
        self.attempts += 1
        return delay

    def reset(self) -> None:
        """Start again from ``initial_s`` (after a successful connection)."""
        self.attempts = 0
        self._delay = self.initial_s
