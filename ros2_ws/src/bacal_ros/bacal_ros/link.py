"""Link supervision of the device drivers: reconnect backoff and link state (pure).

A driver reports here every connect attempt and every failure with the time (seconds of a
monotonic clock, an argument: this module reads no clock and imports no rclpy). A port error
drops the link at once; the other failure kinds a driver declares (the turntable's timeouts,
malformed and error replies) drop it after ``max_failures`` in a row. A link that could not be
opened or that dropped is retried after a delay that starts at ``reconnect_min_s`` and doubles
with every failed attempt up to ``reconnect_max_s``; a successful connect resets it.
"""

from dataclasses import dataclass, field
import math

#: The failure kind every link has: the port itself failed (device vanished, read error).
PORT = 'port'
CONNECTED = 'connected'
DOWN = 'down'


class Backoff:
    """Capped exponential delays between reconnect attempts.

    Parameters
    ----------
    reconnect_min_s : float
        First delay, s (> 0, finite).
    reconnect_max_s : float
        Cap of the doubling delay, s (>= ``reconnect_min_s``, finite).
    """

    def __init__(self, reconnect_min_s: float, reconnect_max_s: float) -> None:
        if not (math.isfinite(reconnect_min_s) and reconnect_min_s > 0):
            raise ValueError(f'reconnect_min_s must be a positive number of seconds, '
                             f'got {reconnect_min_s!r}')
        if not (math.isfinite(reconnect_max_s) and reconnect_max_s >= reconnect_min_s):
            raise ValueError(f'reconnect_max_s must be at least reconnect_min_s='
                             f'{reconnect_min_s!r}, got {reconnect_max_s!r}')
        self.min_s = float(reconnect_min_s)
        self.max_s = float(reconnect_max_s)
        self.attempts = 0
        self.delay_s = self.min_s

    def next_delay(self) -> float:
        """Count a failed attempt and return the delay before the next one, s."""
        delay = self.delay_s
        self.delay_s = min(2.0 * delay, self.max_s)
        self.attempts += 1
        return delay

    def reset(self) -> None:
        """Start again from ``reconnect_min_s`` (after a successful connect)."""
        self.attempts = 0
        self.delay_s = self.min_s


@dataclass
class LinkMonitor:
    """State, counters and reconnect schedule of one device link.

    Parameters
    ----------
    reconnect_min_s : float
        First delay before a reconnect attempt, s (> 0).
    reconnect_max_s : float
        Cap of the doubling delay between attempts, s (>= ``reconnect_min_s``).
    max_failures : int
        Consecutive failures other than ``port`` that drop the link (>= 1).
    kinds : tuple of str
        Failure kinds counted separately (the keys of ``errors``); must include ``PORT``.
    """

    reconnect_min_s: float
    reconnect_max_s: float
    max_failures: int = 1
    kinds: tuple[str, ...] = (PORT,)
    state: str = DOWN
    consecutive_failures: int = 0
    connects: int = 0
    reconnects: int = 0
    drops: int = 0
    open_failures: int = 0
    readings: int = 0
    errors: dict[str, int] = field(default_factory=dict)
    last_error: str = ''
    next_attempt_s: float = -math.inf
    backoff: Backoff = field(init=False)

    def __post_init__(self) -> None:
        self.backoff = Backoff(self.reconnect_min_s, self.reconnect_max_s)
        if self.max_failures < 1:
            raise ValueError(f'max_failures must be at least 1, got {self.max_failures!r}')
        if PORT not in self.kinds:
            raise ValueError(f'kinds must include {PORT!r}, got {self.kinds!r}')
        self.errors = dict.fromkeys(self.kinds, 0)

    @property
    def up(self) -> bool:
        """Whether the link is connected."""
        return self.state == CONNECTED

    @property
    def delay_s(self) -> float:
        """Delay before the attempt after the next failed one, s."""
        return self.backoff.delay_s

    def due(self, now_s: float) -> bool:
        """Return whether a reconnect attempt is due at ``now_s``."""
        return self.state == DOWN and now_s >= self.next_attempt_s

    def wait_s(self, now_s: float) -> float:
        """Return the time left until the next attempt at ``now_s``, s (0 when due or up)."""
        return max(0.0, self.next_attempt_s - now_s) if self.state == DOWN else 0.0

    def connected(self) -> None:
        """Record a successful open (and identification); resets the backoff."""
        if self.connects:
            self.reconnects += 1
        self.connects += 1
        self.state = CONNECTED
        self.consecutive_failures = 0
        self.backoff.reset()

    def open_failed(self, reason: str, now_s: float) -> float:
        """Record a failed connect attempt; return the delay (s) until the next one."""
        self.open_failures += 1
        self.last_error = reason
        return self._schedule(now_s)

    def succeeded(self) -> None:
        """Record a good exchange (a reading)."""
        self.readings += 1
        self.consecutive_failures = 0

    def failed(self, kind: str, reason: str, now_s: float) -> bool:
        """Record a failure of ``kind``; return True if it dropped the link."""
        if kind not in self.errors:
            raise ValueError(f'kind must be one of {self.kinds}, got {kind!r}')
        self.errors[kind] += 1
        self.consecutive_failures += 1
        self.last_error = f'{kind}: {reason}'
        if self.state == CONNECTED and (kind == PORT
                                        or self.consecutive_failures >= self.max_failures):
            self.drops += 1
            self._schedule(now_s)
            return True
        return False

    def _schedule(self, now_s: float) -> float:
        delay = self.backoff.next_delay()
        self.state = DOWN
        self.next_attempt_s = now_s + delay
        return delay
