"""Device emulators of the virtual stand, on bytes: the turntable controller and the block.

Both work on bytes and simulated time only: the caller moves bytes between them and a transport
(:class:`bacal_sim.ptylink.PtyPort`, or a test buffer). The turntable emulator answers
``bacal-scpi/1`` with the device-side parser and reply formatters of
:mod:`bacal_turntable.scpi`; the block emulator encodes ``bacal-frame/1`` with
:mod:`bacal_accel.frame1`. Faults (corrupt bytes, dropped frames) are armed here and counted.
"""

import math

import numpy as np
import numpy.typing as npt

from bacal_accel.codec import Frame, Status
from bacal_accel.frame1 import encode_frame, FRAME_SIZE, SEQ_MODULO, TICK_MODULO
from bacal_sim.scenario import AccelConfig, TableConfig
from bacal_sim.table import Table
from bacal_turntable.codec import CommandError, FramingError, Identity, LineSplitter, Measurement
from bacal_turntable.codec import Status as TableStatus
from bacal_turntable.scpi import (format_ack, format_angle, format_error, format_identity,
                                  format_measurement, format_status, format_system_error, MAX_LINE,
                                  parse_command, QUEUE_OVERFLOW, Request, SETTINGS_CONFLICT)

#: Errors kept for SYST:ERR? (SCPI error queue); a further one replaces the newest by -350.
ERROR_QUEUE = 10
#: Byte of a frame flipped by a corrupt_bytes fault (inside the x channel value).
CORRUPT_OFFSET = 10


class TurntableEmulator:
    """The table controller: one reply line per command line, at simulated time ``t``.

    Parameters
    ----------
    table : Table
        The simulated table (readings, motion).
    config : TableConfig
        Identity, kind and motion limits.
    """

    def __init__(self, table: Table, config: TableConfig) -> None:
        self.table = table
        self.config = config
        self.identity = Identity(*config.identity)
        self.splitter = LineSplitter(MAX_LINE)
        self.errors: list[tuple[int, str]] = []
        self.corrupt_remaining = 0
        self.commands = 0
        self.error_replies = 0
        self.corrupted_replies = 0

    def status(self, t: float) -> TableStatus:
        """Return the controller status at ``t``."""
        motorised = self.table.motorised
        return TableStatus(moving=self.table.moving(t), motorised=motorised, fault=False,
                           remote=motorised)

    def _error(self, code: int, text: str) -> bytes:
        if len(self.errors) >= ERROR_QUEUE:
            self.errors[-1] = (QUEUE_OVERFLOW, 'Queue overflow')
        else:
            self.errors.append((code, text))
        self.error_replies += 1
        return format_error(code, text)

    def handle(self, line: bytes, t: float) -> bytes:
        """Return the reply (with terminator) to one command line at ``t``."""
        self.commands += 1
        try:
            command = parse_command(line)
        except CommandError as exc:
            return self._error(exc.code, exc.text)
        request = command.request
        if request is Request.IDENTIFY:
            return format_identity(self.identity)
        if request is Request.RESET:
            self.errors.clear()
            if self.table.moving(t):
                self.table.stop(t)
            return format_ack()
        if request is Request.MEASURE:
            angle, rate = self.table.reading(t)
            return format_measurement(Measurement(angle, rate, self.status(t)))
        if request is Request.MEASURE_ANGLE:
            return format_angle(self.table.reading(t)[0])
        if request is Request.STATUS:
            return format_status(self.status(t))
        if request is Request.ERROR_QUERY:
            code, text = self.errors.pop(0) if self.errors else (0, 'No error')
            return format_system_error(code, text)
        if request is Request.STOP:
            if self.table.motorised:
                self.table.stop(t)
            return format_ack()
        assert command.angle_deg is not None
        if not self.table.motorised:
            return self._error(SETTINGS_CONFLICT, 'Settings conflict; MOVE on a manual table')
        self.table.move_to(t, command.angle_deg, self.config.max_rate_deg_s,
                           self.config.accel_deg_s2)
        return format_ack()

    def feed(self, data: bytes, t: float) -> bytes:
        """Take bytes from the driver; return every reply they call for, in order."""
        out = bytearray()
        for piece in data.splitlines(keepends=True):
            try:
                self.splitter.feed(piece)
            except FramingError:
                out += self._error(QUEUE_OVERFLOW, f'Queue overflow; line longer than '
                                                   f'{MAX_LINE} bytes')
            while (line := self.splitter.pop()) is not None:
                out += self._corrupt(self.handle(line, t))
        return bytes(out)

    def _corrupt(self, reply: bytes) -> bytes:
        if self.corrupt_remaining <= 0:
            return reply
        self.corrupt_remaining -= 1
        self.corrupted_replies += 1
        data = bytearray(reply)
        data[0] |= 0x80
        return bytes(data)


class AccelEmulator:
    """The block electronics: frames at the device rate from power-on, in simulated time.

    Parameters
    ----------
    config : AccelConfig
        Rate, scale, range, temperature, warm-up, device clock error.
    """

    def __init__(self, config: AccelConfig) -> None:
        self.config = config
        self.powered = False
        self.t_on = 0.0
        self.next_index = 0
        self.drop_remaining = 0
        self.corrupt_remaining = 0
        self.frames_generated = 0
        self.frames_encoded = 0
        self.frames_dropped_fault = 0
        self.frames_corrupted_fault = 0
        self.over_range_frames = 0

    def power_on(self, t: float) -> None:
        """Switch on at ``t``: sequence and device tick restart at zero."""
        self.powered = True
        self.t_on = float(t)
        self.next_index = 0

    def power_off(self) -> None:
        """Switch off: no frames until the next power-on."""
        self.powered = False

    def due_times(self, t: float) -> npt.NDArray[np.float64]:
        """Return the simulated times of the frames due up to ``t`` and mark them as taken."""
        if not self.powered:
            return np.zeros(0)
        rate = self.config.rate_hz
        last = math.floor((t - self.t_on) * rate + 1e-9)
        if last < self.next_index:
            return np.zeros(0)
        k = np.arange(self.next_index, last + 1)
        self.next_index = last + 1
        return self.t_on + k / rate

    def encode(self, times: npt.ArrayLike, y_mps2: npt.ArrayLike) -> bytes:
        """Return the frames for samples at ``times`` [s] with outputs ``y_mps2`` (N, 3) [m/s²].

        Samples must be the ones :meth:`due_times` returned, in order. Armed faults drop or
        corrupt frames here (the sequence counter still advances for a dropped frame).
        """
        tt = np.asarray(times, dtype=float)
        y = np.asarray(y_mps2, dtype=float)
        cfg = self.config
        over = np.abs(y) > cfg.range_mps2
        counts = np.rint(np.clip(y, -cfg.range_mps2, cfg.range_mps2) / cfg.lsb_mps2)
        counts = counts.astype(np.int64)
        age = tt - self.t_on
        index = np.rint(age * cfg.rate_hz).astype(np.int64)
        ticks = np.rint(age * 1e6 * (1.0 + cfg.clock_ppm * 1e-6)).astype(np.int64) % TICK_MODULO
        settled_from = cfg.warmup_s
        out = bytearray()
        for i in range(tt.shape[0]):
            self.frames_generated += 1
            if self.drop_remaining > 0:
                self.drop_remaining -= 1
                self.frames_dropped_fault += 1
                continue
            status = 0
            if over[i].any():
                self.over_range_frames += 1
                status |= int(over[i, 0]) * int(Status.OVER_RANGE_X) \
                    | int(over[i, 1]) * int(Status.OVER_RANGE_Y) \
                    | int(over[i, 2]) * int(Status.OVER_RANGE_Z)
            if age[i] < settled_from:
                status |= int(Status.TEMPERATURE_NOT_SETTLED)
            frame = encode_frame(Frame(int(index[i] % SEQ_MODULO), int(ticks[i]),
                                       (int(counts[i, 0]), int(counts[i, 1]),
                                        int(counts[i, 2])), status, cfg.temperature_c))
            if self.corrupt_remaining > 0:
                self.corrupt_remaining -= 1
                self.frames_corrupted_fault += 1
                frame = frame[:CORRUPT_OFFSET] + bytes([frame[CORRUPT_OFFSET] ^ 0x5A]) \
                    + frame[CORRUPT_OFFSET + 1:]
            out += frame
            self.frames_encoded += 1
        return bytes(out)


__all__ = ['AccelEmulator', 'CORRUPT_OFFSET', 'FRAME_SIZE', 'TurntableEmulator']
