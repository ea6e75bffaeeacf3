"""Synthetic angle / accelerometer / face streams for the run-logic and node tests."""

from dataclasses import dataclass, field
import math
from typing import Any

import numpy as np

from bacal_core.model import Parameters, predict, Stand
from bacal_core.run.logic import NS
from bacal_core.run.plan import Plan
from bacal_core.units import ARCSEC, G0, UG


@dataclass
class Streams:
    """Events of a synthetic run: ('angle'|'accel'|'face', stamp_ns, payload...)."""

    angle_dt: float = 0.2
    window_dt: float = 0.5
    sigma_y: float = 2e-5
    angle_noise_arcsec: float = 0.2
    seed: int = 1
    angle: list[tuple[int, float, float]] = field(default_factory=list)
    accel: list[tuple[int, np.ndarray, np.ndarray]] = field(default_factory=list)
    face: list[tuple[int, int]] = field(default_factory=list)
    truth_y: Any = None

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self.t = 0.0
        self.phi = 0.0
        self._next_window = self.window_dt

    def y_of(self, phi: float) -> np.ndarray:
        """Return the noise-free output at table angle ``phi`` [m/s²]."""
        if self.truth_y is not None:
            return np.asarray(self.truth_y(phi), dtype=float)
        return 9.81 * np.array([0.7 * math.sin(phi), 0.7 * math.sin(phi), math.cos(phi)])

    def set_face(self, face: int) -> None:
        self.face.append((round(self.t * NS), face))

    def _advance(self, duration: float, phi_of_t, sigma_scale: float = 1.0) -> None:
        end = self.t + duration
        n = round(duration / self.angle_dt)
        start = self.t
        for i in range(1, n + 1):
            t = start + i * self.angle_dt
            while self._next_window <= t + 1e-12:
                tw = self._next_window
                mid = phi_of_t(tw - self.window_dt / 2)
                cov = np.diag([self.sigma_y ** 2] * 3)
                y = self.y_of(mid) + sigma_scale * self.rng.normal(0.0, self.sigma_y, 3)
                self.accel.append((round(tw * NS), y, cov))
                self._next_window = round((tw + self.window_dt) / self.window_dt) * self.window_dt
            phi = phi_of_t(t)
            vel = (phi_of_t(t + 1e-3) - phi_of_t(t - 1e-3)) / 2e-3
            noisy = phi + self.rng.normal(0.0, self.angle_noise_arcsec * ARCSEC)
            self.angle.append((round(t * NS), noisy, vel))
        self.t = end

    def hold(self, duration: float, sigma_scale: float = 1.0) -> None:
        """Keep the table still at the current angle for ``duration`` s."""
        phi = self.phi
        self._advance(duration, lambda t: phi, sigma_scale)

    def move_to(self, deg: float, rate_dps: float = 10.0) -> None:
        """Turn the table to ``deg`` at ``rate_dps``."""
        target = math.radians(deg)
        start, t0 = self.phi, self.t
        duration = max(self.angle_dt, abs(target - start) / math.radians(rate_dps))

        def phi_of_t(t: float) -> float:
            s = min(max((t - t0) / duration, 0.0), 1.0)
            return start + s * (target - start)
        self._advance(duration, phi_of_t)
        self.phi = target

    def events(self, order: str = 'stamp') -> list[tuple]:
        """Return all events; ``order`` chooses how the streams interleave on arrival."""
        angle = [('angle', *e) for e in self.angle]
        accel = [('accel', *e) for e in self.accel]
        face = [('face', *e) for e in self.face]
        if order == 'stamp':
            return sorted(angle + accel + face, key=lambda e: (e[1], e[0]))
        if order == 'accel_late':
            # accel delivered 0.6 s (arrival) after its stamp, angle at once.
            keyed = [(e[1], 0, e) for e in angle + face]
            keyed += [(e[1] + int(0.6 * NS), 1, e) for e in accel]
            return [e for _, _, e in sorted(keyed, key=lambda k: (k[0], k[1]))]
        if order == 'angle_late':
            keyed = [(e[1] + int(0.8 * NS), 0, e) for e in angle]
            keyed += [(e[1], 1, e) for e in accel + face]
            return [e for _, _, e in sorted(keyed, key=lambda k: (k[0], k[1]))]
        raise ValueError(order)


def feed(logic, events: list[tuple], flush: bool = True) -> list:
    """Feed events into a RunLogic; return every event it emitted."""
    out = []
    for kind, stamp, *payload in events:
        if kind == 'angle':
            out += logic.add_angle(stamp, payload[0], payload[1])
        elif kind == 'accel':
            out += logic.add_accel(stamp, payload[0], payload[1])
        else:
            out += logic.add_face(stamp, payload[0])
    if flush:
        out += logic.flush()
    return out


PLAN = Plan.build('thesis', step_deg=45.0, half_range_deg=45.0)
STAND = Stand.from_report(gamma_deg=45.0, delta_arcsec=25.0, level_arcsec=(0.0, 0.0),
                          g_local_mps2=9.8192)
TRUTH = Parameters.from_report({'b_x': 250.0, 'b_y': -180.0, 'b_z': 120.0, 'm_x': 150.0,
                                'm_y': -90.0, 'm_z': 210.0, 'eta_xy': 40.0, 'eta_xz': -25.0,
                                'eta_yz': 30.0, 'k_x': 0.0, 'k_y': 0.0, 'k_z': 0.0, 'k_xy': 0.0,
                                'k_xz': 0.0, 'k_yx': 0.0, 'k_yz': 0.0, 'k_zx': 0.0, 'k_zy': 0.0,
                                'e_x': 120.0, 'e_y': -90.0, 'e_z': 200.0, 'beta_x': 15.0,
                                'beta_y': -10.0, 'chi': 8.0})


def synthetic_run(faces=(1, 2), jump_ug=(0.0, 0.0, 0.0)) -> Streams:
    """Return a run of PLAN on ``faces`` with outputs of the TRUTH block (5.5 s a position).

    ``jump_ug`` is added to the biases on face 2 (a power cycle or a shock at the re-mount), μg.
    """
    current = {'face': 1}
    jump = np.asarray(jump_ug, dtype=float) * UG

    def truth_y(phi):
        y = predict(np.array([phi]), current['face'], TRUTH, STAND)[0]
        return (y + (jump if current['face'] == 2 else 0.0)) * G0

    s = Streams(seed=21, angle_dt=0.1, window_dt=0.5, sigma_y=1e-5, truth_y=truth_y)
    s.hold(1.0)
    for face in faces:
        current['face'] = face
        s.set_face(face)
        s.hold(0.5)
        for p in PLAN.positions:
            if p.face == face:
                s.move_to(p.phi_deg, rate_dps=90.0)
                s.hold(5.5)
        s.set_face(0)
        s.hold(1.0)
    s.hold(2.0)
    return s


def held_run(seed: int, plan: Plan, hold_s: float) -> Streams:
    """Return a run of ``plan`` on both faces, each position held ``hold_s`` (60 °/s turns)."""
    s = Streams(seed=seed)
    for face in (1, 2):
        s.set_face(face)
        for p in plan.positions:
            if p.face == face:
                s.move_to(p.phi_deg, rate_dps=60.0)
                s.hold(hold_s)
        s.set_face(0)
        s.hold(2.0)
    s.hold(3.0)
    return s
