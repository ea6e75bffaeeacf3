"""The rotary table of the virtual stand: motion profiles, angle error, bumps.

Angles here are in degrees and times in seconds of simulated time, the units of the turntable
protocol. The table holds a *true* angle (what the physics sees) and reports a *reading*:
reading = true + δφ_periodic(true) + ε_stop + white, where ε_stop is the instrument's random
error at a position (drawn once per move, constant while the table is still) and the white part
is drawn per reading. A motorised controller and the operator both stop when the reading (without
its white part) shows the target, so the true angle ends at target − δφ − ε.
"""

from dataclasses import dataclass
import math

import numpy as np
import numpy.typing as npt

from bacal_sim.physics import periodic_angle_error
from bacal_sim.scenario import TableConfig

Array = npt.NDArray[np.float64]
ARCSEC_DEG = 1.0 / 3600.0
#: Reading range of MOVE targets (DESIGN §4.1).
TARGET_LIMIT_DEG = 360.0


class MotionProfile:
    """A piecewise-constant-acceleration motion from (p0, v0) at t0; rest at the end.

    Parameters
    ----------
    t0 : float
        Start time [s].
    p0, v0 : float
        Start position [deg] and velocity [deg/s].
    segments : list of (duration, acceleration)
        Durations [s] and accelerations [deg/s²] in order.
    """

    def __init__(self, t0: float, p0: float, v0: float,
                 segments: list[tuple[float, float]]) -> None:
        self.t0 = float(t0)
        self.segments = [(max(0.0, d), a) for d, a in segments]
        self.starts = [(float(t0), float(p0), float(v0))]
        t, p, v = self.starts[0]
        for d, a in self.segments:
            p += v * d + 0.5 * a * d * d
            v += a * d
            t += d
            self.starts.append((t, p, v))
        self.t_end = t
        self.p_end = p
        self.turn_deg = abs(p - float(p0))

    @classmethod
    def hold(cls, t0: float, p0: float) -> 'MotionProfile':
        """Return a profile that stays at ``p0``."""
        return cls(t0, p0, 0.0, [])

    @classmethod
    def to_target(cls, t0: float, p0: float, v0: float, target: float, rate: float,
                  accel: float) -> 'MotionProfile':
        """Return the time-optimal move to ``target`` under a rate and an acceleration limit.

        Parameters
        ----------
        t0 : float
            Start time [s].
        p0, v0 : float
            Current position [deg] and velocity [deg/s].
        target : float
            Where to stop [deg].
        rate, accel : float
            Limits [deg/s] and [deg/s²], > 0.
        """
        if not (rate > 0.0 and accel > 0.0):
            raise ValueError(f'rate and accel must be > 0, got {rate!r}, {accel!r}')
        segments: list[tuple[float, float]] = []
        p, v = float(p0), float(v0)
        stop_at = p + v * abs(v) / (2.0 * accel)
        direction = math.copysign(1.0, target - stop_at) if target != stop_at else 0.0
        if direction == 0.0:
            if v != 0.0:
                segments.append((abs(v) / accel, -math.copysign(accel, v)))
            return cls(t0, p0, v0, segments)
        if v * direction < 0.0:
            d = abs(v) / accel
            segments.append((d, direction * accel))
            p += v * d / 2.0
            v = 0.0
        u0 = abs(v)
        dist = abs(target - p)
        peak = math.sqrt(accel * dist + u0 * u0 / 2.0)
        if peak <= rate:
            segments += [((peak - u0) / accel, direction * accel),
                         (peak / accel, -direction * accel)]
        else:
            change = abs(rate - u0) / accel
            sign = 1.0 if rate >= u0 else -1.0
            cruise = dist - abs(rate * rate - u0 * u0) / (2.0 * accel) - rate * rate / (2 * accel)
            segments += [(change, sign * direction * accel), (max(0.0, cruise) / rate, 0.0),
                         (rate / accel, -direction * accel)]
        return cls(t0, p0, v0, segments)

    def state(self, t: npt.ArrayLike) -> tuple[Array, Array]:
        """Return position [deg] and velocity [deg/s] at times ``t`` (held outside the move)."""
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        pos = np.full_like(tt, self.starts[0][1])
        vel = np.zeros_like(tt)
        for k, (d, a) in enumerate(self.segments):
            ts, ps, vs = self.starts[k]
            inside = (tt >= ts) & (tt < ts + d)
            dt = tt[inside] - ts
            pos[inside] = ps + vs * dt + 0.5 * a * dt * dt
            vel[inside] = vs + a * dt
        after = tt >= self.t_end
        pos[after] = self.p_end
        return pos, vel


@dataclass
class Bump:
    """A knock on the table: a damped oscillation that leaves a residual displacement."""

    t0: float
    amplitude_deg: float
    residual_deg: float
    duration_s: float
    frequency_hz: float = 2.0

    def offset(self, t: Array) -> tuple[Array, Array]:
        """Return the angle offset [deg] and its rate [deg/s] at times ``t``."""
        age = t - self.t0
        on = age >= 0.0
        a = np.where(on, age, 0.0)
        decay = np.exp(-a / self.duration_s)
        w = 2.0 * math.pi * self.frequency_hz
        settle = 1.0 - decay
        pos = np.where(on, self.amplitude_deg * decay * np.sin(w * a)
                       + self.residual_deg * settle, 0.0)
        ring = w * np.cos(w * a) - np.sin(w * a) / self.duration_s
        rate = np.where(on, self.amplitude_deg * decay * ring
                        + self.residual_deg * decay / self.duration_s, 0.0)
        return pos, rate

    def active(self, t: float) -> bool:
        """Whether the bump still moves the table noticeably at ``t``."""
        return self.t0 <= t < self.t0 + 10.0 * self.duration_s


class Table:
    """A rotary table: true angle, reading with errors, motorised or manual motion.

    Parameters
    ----------
    config : TableConfig
        Kind, limits, angle-error model.
    rng : numpy.random.Generator
        Draws the per-stop errors (one per move).
    reading_rng : numpy.random.Generator
        Draws the white noise of each reading; separate, so that how often a driver polls does
        not change the rest of a seeded run.
    """

    def __init__(self, config: TableConfig, rng: np.random.Generator,
                 reading_rng: np.random.Generator) -> None:
        self.config = config
        self.rng = rng
        self.reading_rng = reading_rng
        self.motorised = config.kind == 'motorised'
        self.stop_error = self._draw_stop_error()
        start = self._true_for_reading(config.initial_angle_deg)
        self.profile = MotionProfile.hold(0.0, start)
        self.bumps: list[Bump] = []
        self.completed: list[tuple[float, float]] = []
        self._reported_end = 0.0
        self._carry = 0.0

    def _draw_stop_error(self) -> float:
        return float(self.rng.standard_normal()) * self.config.position_noise_arcsec * ARCSEC_DEG

    def periodic_error(self, true_deg: npt.ArrayLike) -> Array:
        """Return δφ [deg] at true angles [deg]."""
        c = self.config
        return np.degrees(periodic_angle_error(
            np.radians(true_deg), c.e1_arcsec * ARCSEC_DEG * math.pi / 180.0,
            math.radians(c.alpha1_deg), c.e2_arcsec * ARCSEC_DEG * math.pi / 180.0,
            math.radians(c.alpha2_deg)))

    def _true_for_reading(self, reading_deg: float) -> float:
        true = reading_deg - self.stop_error
        for _ in range(3):
            true = reading_deg - self.stop_error - float(self.periodic_error(true))
        return true

    def true_angle(self, t: npt.ArrayLike) -> tuple[Array, Array]:
        """Return the true angle [deg] and rate [deg/s] at times ``t`` [s]."""
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        pos, vel = self.profile.state(tt)
        for bump in self.bumps:
            dp, dv = bump.offset(tt)
            pos = pos + dp
            vel = vel + dv
        return pos, vel

    def indicated(self, t: float) -> float:
        """Return the reading [deg] at ``t`` without its white noise (what a person sees)."""
        pos, _ = self.true_angle([t])
        return float(pos[0] + self.periodic_error(pos[0]) + self.stop_error)

    def reading(self, t: float) -> tuple[float, float]:
        """Return one reading [deg] (true + periodic + stop error + white) and the rate [deg/s]."""
        _, vel = self.true_angle([t])
        noise = float(self.reading_rng.standard_normal()) * self.config.reading_noise_arcsec \
            * ARCSEC_DEG
        return self.indicated(t) + noise, float(vel[0])

    def moving(self, t: float) -> bool:
        """Whether the table is moving at ``t`` (a move in progress or a bump ringing)."""
        return t < self.profile.t_end or any(b.active(t) for b in self.bumps)

    def move_to(self, t: float, reading_deg: float, rate: float, accel: float) -> float:
        """Start moving at ``t`` so that the reading ends at ``reading_deg``; return the end time.

        Raises
        ------
        ValueError
            If ``reading_deg`` is outside ±360° or not finite.
        """
        if not (math.isfinite(reading_deg) and abs(reading_deg) <= TARGET_LIMIT_DEG):
            raise ValueError(f'target {reading_deg!r} deg is outside -360..+360')
        self._finish(t)
        self._absorb_bumps(t)
        pos, vel = self.true_angle([t])
        self.stop_error = self._draw_stop_error()
        target = self._true_for_reading(reading_deg)
        self.profile = MotionProfile.to_target(t, float(pos[0]), float(vel[0]), target, rate,
                                               accel)
        return self.profile.t_end

    def stop(self, t: float) -> float:
        """Decelerate to rest from ``t`` at the configured acceleration; return the end time."""
        self._finish(t)
        self._absorb_bumps(t)
        pos, vel = self.true_angle([t])
        v = float(vel[0])
        segments = [] if v == 0.0 else [(abs(v) / self.config.accel_deg_s2,
                                         -math.copysign(self.config.accel_deg_s2, v))]
        self.profile = MotionProfile(t, float(pos[0]), v, segments)
        return self.profile.t_end

    def bump(self, t: float, amplitude_arcsec: float, residual_arcsec: float,
             duration_s: float) -> None:
        """Knock the table at ``t``."""
        self.bumps.append(Bump(t, amplitude_arcsec * ARCSEC_DEG, residual_arcsec * ARCSEC_DEG,
                               duration_s))

    def _absorb_bumps(self, t: float) -> None:
        """Fold finished bumps' residuals into the position before a new profile starts."""
        if not self.bumps:
            return
        pos, _ = self.true_angle([t])
        self.profile = MotionProfile.hold(t, float(pos[0]))
        self.bumps = []

    def _finish(self, t: float) -> None:
        """Report a finished move; carry the distance of one interrupted at ``t`` forward."""
        prof = self.profile
        if prof.turn_deg == 0.0 and self._carry == 0.0:
            return
        if prof.t_end <= t:
            if prof.t_end > self._reported_end:
                self.completed.append((prof.t_end, prof.turn_deg + self._carry))
                self._reported_end = prof.t_end
                self._carry = 0.0
        else:
            self._carry += abs(float(prof.state([t])[0][0]) - prof.starts[0][1])

    def pop_completed(self, t: float) -> list[tuple[float, float]]:
        """Return the (end time, turn size [deg]) of moves that ended up to ``t``, once each."""
        prof = self.profile
        if prof.t_end <= t and prof.t_end > self._reported_end and prof.turn_deg > 0.0:
            self._finish(t)
        out, self.completed = self.completed, []
        return out
