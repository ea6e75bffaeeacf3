"""Run plan of a two-face calibration: the positions to visit, progress and what comes next.

The default is the thesis plan (docs/method.md §4.1): φ ∈ {−45°, …, +45°} ∪ {135°, …, 225°} on
face 1, then the same on face 2 (14 positions a face). The time-symmetric schedule of the same
section visits, per face, the 0° range forward, the 180° range forward and back, then the 0° range
back, so every angle is averaged twice, symmetrically in time (28 positions a face).

Pure module: no clock, no ROS. Angles are radians in the API, degrees only in names of plans
and in the text for the operator.
"""

from dataclasses import dataclass
import math

PLAN_NAMES = ('thesis', 'time_symmetric')
FACES = (1, 2)


class PlanError(ValueError):
    """A plan definition that cannot be used (unknown name, bad step or range)."""


@dataclass(frozen=True)
class PlanPosition:
    """One planned position: the face the block is mounted on and the table angle φ [rad]."""

    face: int
    phi: float

    @property
    def phi_deg(self) -> float:
        """Return φ in degrees."""
        return math.degrees(self.phi)


def angle_difference(a: float, b: float) -> float:
    """Return a − b wrapped into [−π, π) [rad]."""
    return (a - b + math.pi) % (2.0 * math.pi) - math.pi


def _range_deg(centre_deg: float, half_range_deg: float, step_deg: float) -> list[float]:
    count = round(2.0 * half_range_deg / step_deg)
    if count < 1 or abs(count * step_deg - 2.0 * half_range_deg) > 1e-9:
        raise PlanError(f'half_range_deg={half_range_deg:g} is not a whole number of '
                        f'step_deg={step_deg:g} steps either side of the centre')
    return [centre_deg - half_range_deg + i * step_deg for i in range(count + 1)]


@dataclass(frozen=True)
class Plan:
    """An ordered list of planned positions over both faces."""

    name: str
    positions: tuple[PlanPosition, ...]

    def __post_init__(self) -> None:
        for face in FACES:
            if not any(p.face == face for p in self.positions):
                raise PlanError(f'plan {self.name!r} has no position on face {face}')
        bad = [p.face for p in self.positions if p.face not in FACES]
        if bad:
            raise PlanError(f'plan {self.name!r} names face {bad[0]}; faces are 1 and 2')

    @classmethod
    def build(cls, name: str = 'thesis', step_deg: float = 15.0,
              half_range_deg: float = 45.0) -> 'Plan':
        """
        Build a named plan around the centres 0° and 180°.

        Parameters
        ----------
        name : str
            ``'thesis'`` (each angle once, monotonic) or ``'time_symmetric'``.
        step_deg : float
            Step between positions [deg], > 0.
        half_range_deg : float
            Half width of each range [deg], a whole number of steps, ≤ 90.

        Returns
        -------
        Plan
        """
        if name not in PLAN_NAMES:
            raise PlanError(f'plan name {name!r} is unknown; use one of {", ".join(PLAN_NAMES)}')
        if not (math.isfinite(step_deg) and step_deg > 0.0):
            raise PlanError(f'step_deg must be > 0, got {step_deg!r}')
        if not (math.isfinite(half_range_deg) and 0.0 < half_range_deg <= 90.0):
            raise PlanError(f'half_range_deg must be in (0, 90], got {half_range_deg!r}')
        upright = _range_deg(0.0, half_range_deg, step_deg)
        inverted = _range_deg(180.0, half_range_deg, step_deg)
        if name == 'thesis':
            per_face = upright + inverted
        else:
            per_face = upright + inverted + inverted[::-1] + upright[::-1]
        positions = tuple(PlanPosition(face, math.radians(a)) for face in FACES for a in per_face)
        return cls(name, positions)

    def count(self, face: int) -> int:
        """Return the number of planned positions on ``face``."""
        return sum(1 for p in self.positions if p.face == face)


class PlanProgress:
    """Which planned positions have an accepted dwell, and what the operator should do next."""

    def __init__(self, plan: Plan, tolerance_rad: float) -> None:
        if not (math.isfinite(tolerance_rad) and tolerance_rad > 0.0):
            raise PlanError(f'tolerance_rad must be > 0, got {tolerance_rad!r}')
        self.plan = plan
        self.tolerance_rad = tolerance_rad
        self.done = [False] * len(plan.positions)

    def reset(self) -> None:
        """Forget every completed position."""
        self.done = [False] * len(self.plan.positions)

    def match(self, face: int, phi: float) -> int | None:
        """Return the index of the first open position of ``face`` at angle ``phi`` [rad]."""
        for i, pos in enumerate(self.plan.positions):
            if (not self.done[i] and pos.face == face
                    and abs(angle_difference(phi, pos.phi)) <= self.tolerance_rad):
                return i
        return None

    def mark(self, index: int) -> None:
        """Mark the position ``index`` as done."""
        self.done[index] = True

    def done_count(self, face: int) -> int:
        """Return how many positions of ``face`` are done."""
        return sum(1 for i, p in enumerate(self.plan.positions) if p.face == face and self.done[i])

    def face_complete(self, face: int) -> bool:
        """Return True when every position of ``face`` is done."""
        return self.done_count(face) == self.plan.count(face)

    @property
    def complete(self) -> bool:
        """Return True when every position on both faces is done."""
        return all(self.done)

    def next_position(self, face: int) -> PlanPosition | None:
        """Return the next open position of ``face`` in plan order, or None."""
        for i, pos in enumerate(self.plan.positions):
            if pos.face == face and not self.done[i]:
                return pos
        return None

    def face_request(self, mounted: int) -> int:
        """
        Return the face the plan needs now.

        Parameters
        ----------
        mounted : int
            The face the block is on (0 while re-mounting or unknown).

        Returns
        -------
        int
            ``mounted`` while it has open positions, else the first face with open positions,
            0 when the plan is complete.
        """
        if mounted in FACES and not self.face_complete(mounted):
            return mounted
        for face in FACES:
            if not self.face_complete(face):
                return face
        return 0
