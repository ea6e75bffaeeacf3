"""Link supervision of the turntable driver: failure counting and reconnect backoff (pure).

The node reports every transaction's outcome here with the time (seconds of a monotonic
clock, an argument: this module reads no clock). A port error drops the link at once; other
failures (timeouts, malformed or error replies) drop it after ``max_failures`` in a row. A
dropped link is retried after a delay that starts at ``reconnect_min_s`` and doubles with every
failed attempt up to ``reconnect_max_s``; a successful connect resets it.
"""

from dataclasses import dataclass, field
import math

#: Failure kinds counted separately (the keys of :attr:`LinkMonitor.errors`).
FAILURE_KINDS = ('timeout', 'reply', 'device', 'framing', 'port')
CONNECTED = 'connected'
DOWN = 'down'


@dataclass
class LinkMonitor:
    """State and counters of one device link.

    Parameters
    ----------
    reconnect_min_s : float
        First delay before a reconnect attempt after the link dropped, s (> 0).
    reconnect_max_s : float
        Cap of the doubling delay between attempts, s (>= ``reconnect_min_s``).
    max_failures : int
        Consecutive non-port failures that drop the link (>= 1).
    """

    reconnect_min_s: float
    reconnect_max_s: float
    max_failures: int
    state: str = DOWN
    consecutive_failures: int = 0
    connects: int = 0
    reconnects: int = 0
    drops: int = 0
    open_failures: int = 0
    readings: int = 0
    errors: dict[str, int] = field(default_factory=lambda: dict.fromkeys(FAILURE_KINDS, 0))
    last_error: str = ''
    next_attempt_s: float = -math.inf
    delay_s: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.reconnect_min_s) and self.reconnect_min_s > 0):
            raise ValueError(f'reconnect_min_s must be a positive number of seconds, '
                             f'got {self.reconnect_min_s!r}')
        if not (math.isfinite(self.reconnect_max_s)
                and self.reconnect_max_s >= self.reconnect_min_s):
            raise ValueError(f'reconnect_max_s must be at least reconnect_min_s='
                             f'{self.reconnect_min_s!r}, got {self.reconnect_max_s!r}')
        if self.max_failures < 1:
            raise ValueError(f'max_failures must be at least 1, got {self.max_failures!r}')
        self.delay_s = self.reconnect_min_s

    @property
    def up(self) -> bool:
        """Whether the link is connected."""
        return self.state == CONNECTED

    def due(self, now_s: float) -> bool:
        """Return whether a reconnect attempt is due at ``now_s``."""
        return self.state == DOWN and now_s >= self.next_attempt_s

    def connected(self) -> None:
        """Record a successful open and identification; resets the backoff."""
        if self.connects:
            self.reconnects += 1
        self.connects += 1
        self.state = CONNECTED
        self.consecutive_failures = 0
        self.delay_s = self.reconnect_min_s

    def open_failed(self, reason: str, now_s: float) -> float:
        """Record a failed connect attempt; return the delay (s) until the next one."""
        self.open_failures += 1
        self.last_error = reason
        return self._schedule(now_s)

    def succeeded(self) -> None:
        """Record a good reading."""
        self.readings += 1
        self.consecutive_failures = 0

    def failed(self, kind: str, reason: str, now_s: float) -> bool:
        """Record a failed transaction of ``kind``; return True if the link is now dropped."""
        if kind not in self.errors:
            raise ValueError(f'kind must be one of {FAILURE_KINDS}, got {kind!r}')
        self.errors[kind] += 1
        self.consecutive_failures += 1
        self.last_error = f'{kind}: {reason}'
        if self.state == CONNECTED and (kind == 'port'
                                        or self.consecutive_failures >= self.max_failures):
            self.state = DOWN
            self.drops += 1
            self._schedule(now_s)
            return True
        return False

    def _schedule(self, now_s: float) -> float:
        delay = self.delay_s
        self.state = DOWN
        self.next_attempt_s = now_s + delay
        self.delay_s = min(2.0 * delay, self.reconnect_max_s)
        return delay
