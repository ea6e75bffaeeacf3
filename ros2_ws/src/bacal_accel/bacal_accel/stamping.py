"""Stamps from the device tick: when a frame was measured, however late the driver read it.

A frame's device tick says when the block measured it in device time; the node clock says when
the driver read it. The difference ``offset = read time - device time`` is the true clock offset
plus the read latency, and the latency is never negative, so the lowest offset seen is the best
estimate of the true one. Because the device clock's rate differs from the node clock's, an old
low offset is let grow at ``tolerance_ppm`` of the device time since (the bound of that rate
error): the estimate is ``m = min(m + tolerance * elapsed device time, offset)`` and a tick's
stamp is ``device time + m``.

Stamping at the read time instead puts every frame that waited in a buffer (a loaded PC, a
serial backlog) late by that wait: on the virtual stand under load windows were stamped a whole
dwell late and averaged into the next position. Here a stamp is late by the latency of the best
read, plus, while no read is better (a backlog of Δ seconds), at most ``(tolerance + rate
error) Δ`` (200 ppm: 8 ms after 40 s). ``tolerance_ppm`` must bound the rate error: a device
clock slower than that drifts the stamps early without limit. The tick wraps
(``tick_modulo``); a device that restarts its tick (power cycle) only moves the unwrapped
device time forward, and the next read sets the offset anew.
"""

#: Nanoseconds per microsecond of device tick.
NS_PER_US = 1000


class DeviceClock:
    """Map device ticks to the node clock through the lowest-latency read.

    Parameters
    ----------
    tolerance_ppm : float
        Bound of the device tick's rate error against the node clock, ppm (> 0).
    tick_modulo : int
        The tick wraps at this many microseconds (``2**32`` for ``bacal-frame/1``).
    """

    def __init__(self, tolerance_ppm: float, tick_modulo: int) -> None:
        if not tolerance_ppm > 0.0:
            raise ValueError(f'tolerance_ppm must be > 0, got {tolerance_ppm!r}')
        if tick_modulo < 2:
            raise ValueError(f'tick_modulo must be >= 2, got {tick_modulo!r}')
        self.tolerance = tolerance_ppm * 1e-6
        self.modulo = tick_modulo
        self.reset()

    def reset(self) -> None:
        """Forget every read (a new link: nothing is known of the device's clock)."""
        self._tick: int | None = None
        self._device_ns = 0
        self._offset_ns = 0
        self.latency_ns = 0

    @property
    def started(self) -> bool:
        """Tell whether a read was observed since the start or the last `reset`."""
        return self._tick is not None

    def observe(self, tick_us: int, read_ns: int) -> None:
        """
        Take the tick of a frame and a time it had been read by.

        Parameters
        ----------
        tick_us : int
            Device tick of the frame, µs (0 … ``tick_modulo - 1``).
        read_ns : int
            Node clock, ns, at or after the frame was read (the time of the read that
            delivered it).
        """
        if self._tick is None:
            self._device_ns, self._offset_ns = 0, read_ns
        else:
            step_ns = ((tick_us - self._tick) % self.modulo) * NS_PER_US
            self._device_ns += step_ns
            self._offset_ns = min(self._offset_ns + round(self.tolerance * step_ns),
                                  read_ns - self._device_ns)
        self._tick = tick_us
        self.latency_ns = read_ns - self._device_ns - self._offset_ns

    def stamp_ns(self, tick_us: int) -> int:
        """
        Return the node time, ns, at which the block measured a frame of tick ``tick_us``.

        The frame must be the last observed or one before it (within one tick wrap).
        """
        if self._tick is None:
            raise RuntimeError('no frame observed yet: call observe first')
        back_ns = ((self._tick - tick_us) % self.modulo) * NS_PER_US
        return self._device_ns - back_ns + self._offset_ns
