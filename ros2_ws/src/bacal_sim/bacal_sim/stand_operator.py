"""The simulated operator: mounts the block, re-mounts it on request, turns a manual table.

The operator is an event scheduler in simulated time. It reacts to what the graph asks
(``/bacal/run/next_angle``, ``/bacal/run/face_request``) and returns actions for the stand to
carry out at their times: announce a face, take the block off, mount it on a face, turn the table
(a quick turn at human speed that overshoots, a pause, a slow correction to where the reading
shows the target within the operator's scatter, then hands off).

At a table with a display only (``OperatorConfig.display``) the operator also reads it: once the
correction has set the table, and whenever the run asks for a reading (``/bacal/run/status``
state ``waiting_for_data`` or ``waiting_for_reading``), ``read_s`` later — again every
``REREAD_READS`` × ``read_s`` while the run keeps asking (a line typed before the driver opened
its port is gone). The stand types what the display shows (`VirtualStand`); the second readings
listed in ``misread`` are typed ``misread_arcsec`` off.
"""

from dataclasses import dataclass
import math

import numpy as np

from bacal_sim.scenario import OperatorConfig
from bacal_sim.table import TARGET_LIMIT_DEG

ARCSEC_DEG = 1.0 / 3600.0
#: Run states in which the operator is asked to read the display.
ASKING = ('waiting_for_data', 'waiting_for_reading')
#: Read again after this many ``read_s`` while the run still asks.
REREAD_READS = 10


@dataclass(frozen=True)
class Action:
    """Something the operator does at time ``t`` [s].

    kind is 'announce' (publish ``face`` on /bacal/run/face: 0 while re-mounting), 'unmount'
    (take the block off), 'mount' (put it on ``face``), 'turn' (move the table reading to
    ``target_deg`` at ``rate_deg_s`` / ``accel_deg_s2``), 'read' (type the display's reading,
    ``misread_arcsec`` off; ``asked``: because the run asked, forgotten when it stops asking).
    """

    t: float
    kind: str
    face: int = 0
    target_deg: float = 0.0
    rate_deg_s: float = 0.0
    accel_deg_s2: float = 0.0
    final: bool = False
    misread_arcsec: float = 0.0
    asked: bool = False


class Operator:
    """The simulated operator.

    Parameters
    ----------
    config : OperatorConfig
        Timings, turning behaviour, power mode.
    manual_table : bool
        Whether the operator turns the table (a motorised table is driven over the protocol).
    rng : numpy.random.Generator
        Draws where the operator leaves the reading.
    """

    def __init__(self, config: OperatorConfig, manual_table: bool,
                 rng: np.random.Generator) -> None:
        self.config = config
        self.manual_table = manual_table
        self.rng = rng
        self.pending: list[Action] = []
        self.face = 0
        self.face_target = 0
        self.busy_until = 0.0
        self.last_target: float | None = None
        self.rejected_targets: list[float] = []
        self.run_state = ''
        self.second_readings = 0

    def start(self, t: float) -> None:
        """Mount the block on face 1 at the start and announce it after ``mount_s``."""
        self.face_target = 1
        done = t + self.config.mount_s
        self.busy_until = done
        self._schedule(Action(done, 'mount', face=1))
        self._schedule(Action(done, 'announce', face=1))

    def _schedule(self, action: Action) -> None:
        self.pending.append(action)
        self.pending.sort(key=lambda a: a.t)

    def on_face_request(self, t: float, face: int) -> bool:
        """React to a face request at ``t``; return whether a re-mount was started.

        0 (plan complete) and the face already mounted or being mounted need nothing.
        """
        if face not in (1, 2) or face == self.face_target:
            return False
        self.face_target = face
        begin = max(t + self.config.reaction_s, self.busy_until)
        done = begin + self.config.remount_s
        self.busy_until = done
        self._schedule(Action(begin, 'announce', face=0))
        self._schedule(Action(begin, 'unmount'))
        self._schedule(Action(done, 'mount', face=face))
        self._schedule(Action(done, 'announce', face=face))
        return True

    def on_next_angle(self, t: float, angle_rad: float) -> bool:
        """React to a new next angle [rad] at ``t``; return whether a turn was scheduled.

        NaN (no next angle), a motorised table and a repeat of the last target need nothing; a
        target the table cannot reach (beyond ±360° with the overshoot) is refused and kept in
        :attr:`rejected_targets` [deg].
        """
        if not self.manual_table or not math.isfinite(angle_rad):
            return False
        target = math.degrees(angle_rad)
        if abs(target) + self.config.overshoot_deg > TARGET_LIMIT_DEG:
            self.rejected_targets.append(target)
            return False
        if self.last_target is not None and abs(target - self.last_target) < 1e-9:
            return False
        self.last_target = target
        self.pending = [a for a in self.pending if a.kind != 'turn']
        begin = max(t + self.config.reaction_s, self.busy_until)
        self._schedule(Action(begin, 'turn', target_deg=target,
                              rate_deg_s=self.config.turn_rate_deg_s,
                              accel_deg_s2=self.config.turn_accel_deg_s2, final=False))
        return True

    def on_run_state(self, t: float, state: str) -> bool:
        """React to the run state at ``t``; return whether a reading was scheduled."""
        display = self.config.display
        previous, self.run_state = self.run_state, state
        if display is None or state == previous:
            return False
        self.pending = [a for a in self.pending if not a.asked]
        if state not in ASKING:
            return False
        misread = 0.0
        if state == 'waiting_for_reading':
            self.second_readings += 1
            if self.second_readings in display.misread:
                misread = display.misread_arcsec
        self._schedule(Action(t + display.read_s, 'read', misread_arcsec=misread, asked=True))
        return True

    def first_turn_target(self, current_deg: float, target_deg: float) -> float:
        """Return where the quick turn ends: past the target by the overshoot."""
        direction = math.copysign(1.0, target_deg - current_deg)
        return target_deg + direction * self.config.overshoot_deg

    def after_turn(self, action: Action, end_t: float) -> None:
        """Schedule the correction after a quick turn that ends at ``end_t``."""
        c = self.config
        if action.final:
            if c.display is not None:
                self._schedule(Action(end_t + c.display.read_s, 'read'))
            return
        leave = action.target_deg + float(self.rng.standard_normal()) * c.final_error_arcsec \
            * ARCSEC_DEG
        self._schedule(Action(end_t + c.pause_s, 'turn', target_deg=leave,
                              rate_deg_s=c.correction_rate_deg_s,
                              accel_deg_s2=c.turn_accel_deg_s2, final=True))

    def due(self, t: float) -> list[Action]:
        """Return (and forget) the actions due up to ``t``, in time order."""
        out = [a for a in self.pending if a.t <= t]
        self.pending = [a for a in self.pending if a.t > t]
        for a in out:
            if a.kind == 'mount':
                self.face = a.face
            elif a.kind == 'unmount':
                self.face = 0
            elif a.asked and self.config.display is not None:
                self._schedule(Action(a.t + REREAD_READS * self.config.display.read_s, 'read',
                                      misread_arcsec=a.misread_arcsec, asked=True))
        return out
