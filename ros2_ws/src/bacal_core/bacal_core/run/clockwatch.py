"""Watchdog of the simulated clock: whether ``/clock`` advanced in the last wall seconds.

A node on sim time (``use_sim_time: true``) sees its ROS clock stand still when ``/clock``
stops, and so do its ROS timers: a stall must be judged on a wall (steady) clock. The node
feeds `ClockWatch.update` with its ROS clock reading and a steady wall time on a steady-clock
timer; the watch says whether the clock is ``waiting`` (no ``/clock`` value yet), ``running``
or ``stalled`` (no advance for ``threshold_s`` wall seconds) and returns the transitions, so
the node logs and reports each once and can clear the report when ``/clock`` resumes.

Pure module: no rclpy.
"""

from dataclasses import dataclass
import math

#: The states of a `ClockWatch`.
STATES = ('waiting', 'running', 'stalled')


@dataclass(frozen=True)
class ClockEvent:
    """
    A change of state of the watched clock.

    Attributes
    ----------
    state : str
        The new state: ``stalled`` (``/clock`` stopped advancing) or ``running`` (it resumed).
    wall_s : float
        Wall seconds the clock had not advanced: ``threshold_s`` or more at ``stalled``, the
        whole stall at ``running``.
    clock_s : float
        The clock value at the transition [s].
    """

    state: str
    wall_s: float
    clock_s: float


class ClockWatch:
    """
    Track the last value of a clock and the wall time it last advanced.

    Parameters
    ----------
    threshold_s : float
        Wall seconds without an advance after which the clock counts as stalled, > 0.
    """

    def __init__(self, threshold_s: float) -> None:
        if not (math.isfinite(threshold_s) and threshold_s > 0.0):
            raise ValueError(f'clock stall threshold must be a positive number of wall seconds, '
                             f'got {threshold_s!r}')
        self.threshold_s = float(threshold_s)
        self.state = 'waiting'
        self.clock_ns: int | None = None
        self.advanced_wall_s: float | None = None
        self.started_wall_s: float | None = None
        self.stalls = 0

    def update(self, clock_ns: int, wall_s: float) -> list[ClockEvent]:
        """
        Take one reading and return the transitions it makes (empty, or one event).

        Parameters
        ----------
        clock_ns : int
            The watched clock's value [ns]; 0 or less means no ``/clock`` received yet.
        wall_s : float
            Steady wall time of the reading [s] (e.g. ``time.monotonic()``).

        Returns
        -------
        list of ClockEvent
            ``stalled`` when the clock has not advanced for ``threshold_s`` wall seconds,
            ``running`` when a stalled clock advanced again; nothing otherwise.
        """
        if self.started_wall_s is None:
            self.started_wall_s = wall_s
        if clock_ns <= 0:
            return []
        if self.clock_ns is None or clock_ns > self.clock_ns:
            stalled_for = self.stalled_s(wall_s)
            self.clock_ns = clock_ns
            self.advanced_wall_s = wall_s
            if self.state == 'stalled':
                self.state = 'running'
                return [ClockEvent('running', stalled_for, clock_ns / 1e9)]
            self.state = 'running'
            return []
        if self.state == 'running' and self.stalled_s(wall_s) >= self.threshold_s:
            self.state = 'stalled'
            self.stalls += 1
            return [ClockEvent('stalled', self.stalled_s(wall_s), clock_ns / 1e9)]
        return []

    def stalled_s(self, wall_s: float) -> float:
        """Return the wall seconds since the clock last advanced (0 before any value)."""
        if self.advanced_wall_s is None:
            return 0.0
        return max(0.0, wall_s - self.advanced_wall_s)

    def waiting_s(self, wall_s: float) -> float:
        """Return the wall seconds spent waiting for a first clock value (0 once it came)."""
        if self.state != 'waiting' or self.started_wall_s is None:
            return 0.0
        return max(0.0, wall_s - self.started_wall_s)
