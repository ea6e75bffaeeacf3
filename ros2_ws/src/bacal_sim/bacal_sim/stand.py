"""The virtual stand: physics, table, operator, faults and both devices on one simulated clock.

:class:`VirtualStand` is driven from outside with simulated times (``advance(t)``); it never
reads a clock itself. Events (operator actions, faults) are applied at their own times, and the
accelerometer frames up to each event are generated before it, so a re-mount or a bump lands on
the right sample whatever the caller's tick. The ROS node (:mod:`bacal_sim.virtual_stand`) only
maps wall time to simulated time, publishes ``/clock`` and the face, and feeds the operator what
the graph asks. At a display-only table (scenario ``operator.display``) the turntable pty carries
the operator's typed readings (``bacal-display/1``) instead of the controller's replies.
"""

from dataclasses import asdict
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import numpy.typing as npt
import yaml

from bacal_core.files.truth import Truth
from bacal_core.parameters import DRIFT_NAMES, jump_names, PARAMETER_NAMES
from bacal_core.run.config import format_parameter_file
from bacal_sim.devices import AccelEmulator, FRAME_SIZE, TurntableEmulator
from bacal_sim.physics import BiasProcess, BlockNoise, BlockTruth, IN_HAND_NOISE, output_to_mps2
from bacal_sim.ptylink import PtyPort
from bacal_sim.scenario import Fault, Scenario
from bacal_sim.stand_operator import Action, Operator
from bacal_sim.table import Table
from bacal_turntable.display import format_reading, NAME as DISPLAY_DIALECT


class SimClock:
    """Map wall time to simulated time: t_sim = speed · (wall − wall_start).

    Parameters
    ----------
    speed : float
        Simulated seconds per wall second, > 0.
    wall_start : float
        Wall time [s] at which the simulation starts (t_sim = 0).
    epoch_s : float
        Offset added for ``/clock`` stamps [s].
    """

    def __init__(self, speed: float, wall_start: float, epoch_s: float = 0.0) -> None:
        if not (math.isfinite(speed) and speed > 0.0):
            raise ValueError(f'speed must be a positive number, got {speed!r}')
        self.speed = float(speed)
        self.wall_start = float(wall_start)
        self.epoch_s = float(epoch_s)

    def sim_time(self, wall: float) -> float:
        """Return simulated seconds since the start at wall time ``wall``."""
        return max(0.0, (wall - self.wall_start) * self.speed)

    def stamp(self, wall: float) -> float:
        """Return the ``/clock`` value [s] at wall time ``wall``."""
        return self.epoch_s + self.sim_time(wall)

    def wall_time(self, t_sim: float) -> float:
        """Return the wall time at which simulated time ``t_sim`` is reached."""
        return self.wall_start + t_sim / self.speed


#: What a Linux pty holds before writes are cut short, measured [bytes].
TTY_BUFFER_BYTES = 20480


class VirtualStand:
    """The complete virtual stand.

    Parameters
    ----------
    scenario : Scenario
        Truth and configuration.
    seed : int
        Seed of every random draw (noise, angle errors, operator, turn-on offsets).
    tty_dir : pathlib.Path or None
        Directory for the device symlinks ``turntable`` and ``accel``; None: no ptys (the
        caller moves bytes with :meth:`accel_bytes` / :meth:`turntable_io`).
    speed : float
        Simulated seconds per wall second: each port holds ``speed - 1`` tty buffers of backlog
        (`ptylink.PtyPort`), so a driver may stall as long in device time as at real speed.
    """

    def __init__(self, scenario: Scenario, seed: int, tty_dir: Path | None = None,
                 speed: float = 1.0) -> None:
        self.scenario = scenario
        self.seed = int(seed)
        streams = np.random.SeedSequence(self.seed).spawn(6)
        rng = [np.random.default_rng(s) for s in streams]
        self.block_truth = BlockTruth(scenario)
        self.noise = BlockNoise(scenario.noise, scenario.accel.rate_hz, rng[0])
        self.bias = BiasProcess(scenario.noise, scenario.transient, rng[1])
        self.table = Table(scenario.table, rng[2], rng[5])
        self.operator = Operator(scenario.operator, scenario.table.kind == 'manual', rng[3])
        self.hand_rng = rng[4]
        self.turntable = TurntableEmulator(self.table, scenario.table)
        self.accel = AccelEmulator(scenario.accel)
        self.tty_dir = tty_dir
        self.ports: dict[str, PtyPort] = {}
        if tty_dir is not None:
            backlog = int(TTY_BUFFER_BYTES * max(0.0, speed - 1.0))
            self.ports = {'turntable': PtyPort(tty_dir / 'turntable', backlog),
                          'accel': PtyPort(tty_dir / 'accel', backlog)}
        self.t = 0.0
        self.face = 0
        self.setups: list[dict[str, Any]] = []
        self.faults: list[tuple[float, str, Fault]] = sorted(
            ((f.at_s, 'start', f) for f in scenario.faults if not f.averaging),
            key=lambda e: e[0])
        self.triggered = [f for f in scenario.faults if f.averaging]
        self.averaging_phases = 0
        self.run_state = ''
        self.fault_log: list[dict[str, Any]] = []
        self.accel_buffer = bytearray()
        self.typed: list[tuple[float, float]] = []
        self.typed_buffer = bytearray()
        self.frames_lost_link = 0
        self.frames_lost_hang = 0
        self.commands_unanswered = 0
        self.links_down: set[str] = set()
        self.hung: set[str] = set()
        self.clock_stalls: list[float] = []  # clock_stall faults due: wall s, for the node
        self.started = False

    # --- lifecycle ------------------------------------------------------------------------

    def start(self) -> None:
        """Open the ptys, power the block on and let the operator mount it on face 1."""
        for port in self.ports.values():
            port.create()
        self.bias.power_on()
        self.accel.power_on(0.0)
        self.operator.start(0.0)
        self.started = True

    def close(self) -> None:
        """Hang up both links and remove the symlinks."""
        for port in self.ports.values():
            port.close()

    # --- inputs from the graph ------------------------------------------------------------

    def on_face_request(self, t: float, face: int) -> bool:
        """Pass a ``/bacal/run/face_request`` value received at ``t`` to the operator."""
        return self.operator.on_face_request(max(t, self.t), int(face))

    def on_next_angle(self, t: float, angle_rad: float) -> bool:
        """Pass a ``/bacal/run/next_angle`` value [rad] received at ``t`` to the operator."""
        return self.operator.on_next_angle(max(t, self.t), float(angle_rad))

    def on_run_state(self, t: float, state: str) -> bool:
        """Pass the ``/bacal/run/status`` state received at ``t`` to the operator.

        A change into ``averaging`` also counts the averaging phases and arms the faults that
        count their time from that phase (`Fault.averaging`).
        """
        t = max(t, self.t)
        if state == 'averaging' and self.run_state != 'averaging':
            self.averaging_phases += 1
            due = [f for f in self.triggered if f.averaging == self.averaging_phases]
            self.faults += [(t + f.at_s, 'start', f) for f in due]
            self.faults.sort(key=lambda e: e[0])
        self.run_state = state
        return self.operator.on_run_state(t, state)

    # --- simulation -----------------------------------------------------------------------

    def _next_event_time(self) -> float:
        times = [a.t for a in self.operator.pending[:1]] + [f[0] for f in self.faults[:1]]
        return min(times) if times else math.inf

    def advance(self, t: float) -> list[int]:
        """Advance the simulation to ``t`` [s]; return the faces the operator announced.

        Frames due up to ``t`` are written to the accel pty (or kept for :meth:`accel_bytes`).
        """
        if not self.started:
            raise RuntimeError('VirtualStand.advance() before start()')
        announced: list[int] = []
        while True:
            t_event = self._next_event_time()
            if t_event > t:
                break
            self._generate(t_event)
            if self.operator.pending and self.operator.pending[0].t == t_event:
                for action in self.operator.due(t_event):
                    announced += self._apply(action)
            else:
                self._apply_fault(*self.faults.pop(0))
        self._generate(t)
        self.t = max(self.t, t)
        return announced

    def _apply(self, action: Action) -> list[int]:
        t = action.t
        if action.kind == 'announce':
            return [action.face]
        if action.kind == 'read':
            self._type_reading(t, action.misread_arcsec)
            return []
        if action.kind == 'unmount':
            self.face = 0
            if self.scenario.operator.power == 'cycled':
                self.accel.power_off()
            return []
        if action.kind == 'mount':
            self.face = action.face
            cycled = self.scenario.operator.power == 'cycled'
            if cycled and not self.accel.powered:
                self.bias.power_on()
                self.accel.power_on(t)
            self.bias.kick(max(t, self._last_kick()), self.scenario.transient.reference_turn_deg)
            self.setups.append({'face': action.face, 'mounted_at_s': t,
                                'power_on': self.bias.power_ons,
                                'turn_on_offset_ug': (self.bias.turn_on * 1e6).tolist()})
            return []
        current = self.table.indicated(t)
        target = action.target_deg if action.final else \
            self.operator.first_turn_target(current, action.target_deg)
        end = self.table.move_to(t, target, action.rate_deg_s, action.accel_deg_s2)
        self.operator.after_turn(action, end)
        return []

    def _type_reading(self, t: float, misread_arcsec: float) -> None:
        """Type what the display shows at ``t`` (rounded to its resolution) into the table pty."""
        display = self.scenario.operator.display
        assert display is not None
        step = display.resolution_arcsec / 3600.0
        shown = round(self.table.reading(t)[0] / step) * step + misread_arcsec / 3600.0
        self.typed.append((t, shown))
        line = format_reading(shown)
        port = self.ports.get('turntable')
        if port is not None:
            if self.link_up('turntable') and 'turntable' not in self.hung:
                port.write(line)
        else:
            self.typed_buffer += line

    def _last_kick(self) -> float:
        return self.bias.kicks[-1].t if self.bias.kicks else 0.0

    def _apply_fault(self, t: float, phase: str, fault: Fault) -> None:
        entry = {'kind': fault.kind, 'device': fault.device, 'at_s': t, 'phase': phase}
        if fault.kind == 'hang':
            if phase == 'start':
                self.hung.add(fault.device)
                self.faults.append((t + fault.duration_s, 'end', fault))
                self.faults.sort(key=lambda e: e[0])
            else:
                self.hung.discard(fault.device)
                if fault.device == 'turntable':
                    self.turntable.splitter.clear()  # it forgets what came while it hung
        elif fault.kind == 'link_drop':
            port = self.ports.get(fault.device)
            if phase == 'start':
                if port is not None:
                    port.close()
                self.links_down.add(fault.device)
                self.faults.append((t + fault.duration_s, 'end', fault))
                self.faults.sort(key=lambda e: e[0])
            else:
                if port is not None:
                    port.create()
                if fault.device == 'turntable':
                    self.turntable.splitter.clear()  # a half line from before is gone
                self.links_down.discard(fault.device)
        elif fault.kind == 'clock_stall':
            self.clock_stalls.append(fault.duration_s)
        elif fault.kind == 'bump':
            self.table.bump(t, fault.amplitude_arcsec, fault.residual_arcsec, fault.duration_s)
        elif fault.kind == 'drop_frames':
            self.accel.drop_remaining += fault.count
        elif fault.device == 'accel':
            self.accel.corrupt_remaining += fault.count
        else:
            self.turntable.corrupt_remaining += fault.count
        self.fault_log.append(entry)

    def link_up(self, device: str) -> bool:
        """Whether the link of ``device`` is up (no link_drop fault in progress)."""
        return device not in self.links_down

    def _generate(self, t: float) -> None:
        """Generate and send the frames due up to ``t``."""
        times = self.accel.due_times(t)
        if times.shape[0] == 0:
            self._kicks(t)
            return
        self._kicks(float(times[-1]))
        y = self.block_output(times)
        data = self.accel.encode(times, output_to_mps2(y))
        if not self.link_up('accel'):
            self.frames_lost_link += len(data) // FRAME_SIZE
            return
        if 'accel' in self.hung:
            self.frames_lost_hang += len(data) // FRAME_SIZE
            return
        port = self.ports.get('accel')
        if port is not None:
            port.write(data)
        else:
            self.accel_buffer += data

    def _kicks(self, t: float) -> None:
        for t_end, turn in self.table.pop_completed(t):
            self.bias.kick(max(t_end, self._last_kick()), turn)

    def block_output(self, times: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Return the block output [g0] at sample times (N,) with noise, bias and transients."""
        tt = np.asarray(times, dtype=float)
        phi, _ = self.table.true_angle(tt)
        y = self.block_truth.output(np.radians(phi), self.face)
        y = y + self.bias.offset(tt) + self.noise.sample(tt.shape[0])
        if self.face == 0:
            y = y + self.hand_rng.standard_normal(y.shape) * IN_HAND_NOISE
        return y

    # --- byte access without ptys (tests) and turntable service ---------------------------

    def accel_bytes(self) -> bytes:
        """Return and clear the frames produced without a pty."""
        out = bytes(self.accel_buffer)
        self.accel_buffer.clear()
        return out

    def turntable_io(self, data: bytes, t: float) -> bytes:
        """Answer turntable command bytes received at ``t``; return the reply bytes.

        While the controller hangs (a ``hang`` fault) it answers nothing and forgets the bytes.
        """
        if 'turntable' in self.hung:
            self.commands_unanswered += data.count(b'\n')
            return b''
        return self.turntable.feed(data, max(t, self.t))

    def service_turntable(self, t: float) -> int:
        """Read the turntable pty, answer at ``t``; return the number of bytes read."""
        port = self.ports.get('turntable')
        if port is None or not port.is_open:
            return 0
        data = port.read()
        if data:
            port.write(self.turntable_io(data, t))
        return len(data)

    # --- reporting ------------------------------------------------------------------------

    def counters(self) -> dict[str, int]:
        """Count frames, faults and bytes, for diagnostics and tests."""
        acc, tt = self.accel, self.turntable
        out = {'frames_generated': acc.frames_generated, 'frames_encoded': acc.frames_encoded,
               'frames_dropped_fault': acc.frames_dropped_fault,
               'frames_corrupted_fault': acc.frames_corrupted_fault,
               'frames_lost_link': self.frames_lost_link,
               'frames_lost_hang': self.frames_lost_hang,
               'turntable_commands_unanswered': self.commands_unanswered,
               'over_range_frames': acc.over_range_frames,
               'turntable_commands': tt.commands, 'turntable_error_replies': tt.error_replies,
               'turntable_corrupted_replies': tt.corrupted_replies}
        for name, port in self.ports.items():
            out[f'{name}_bytes_written'] = port.bytes_written
            out[f'{name}_bytes_dropped'] = port.bytes_dropped
            out[f'{name}_opens'] = port.opens
        return out

    def truth(self) -> Truth:
        """Return what was simulated (parameters, stand, injected errors) as a `Truth`.

        ``parameters`` are the 24, then the drift rates d_* and, when the block is power-cycled
        for face 2, its turn-on bias jumps jump2_b_* (face 2 minus face 1); e_* are relative to
        the scenario's nominal mounting R_n (`bacal_core.files.truth`).
        """
        sc = self.scenario
        p = self.block_truth.params
        stand = sc.stand
        values = {name: float(sc.parameters[name]) for name in PARAMETER_NAMES}
        values.update({name: float(rate)
                       for name, rate in zip(DRIFT_NAMES, sc.noise.drift_ug_per_h)})
        first = next((s for s in self.setups if s['face'] == 1), None)
        second = next((s for s in reversed(self.setups) if s['face'] == 2), None)
        if sc.operator.power == 'cycled' and first is not None and second is not None:
            values.update({name: float(b - a) for name, a, b in zip(
                jump_names(2), first['turn_on_offset_ug'], second['turn_on_offset_ug'])})
        sections: dict[str, Any] = {
            'scenario': sc.name, 'seed': self.seed,
            'errors': {'noise': asdict(sc.noise), 'transient': asdict(sc.transient),
                       'torsion': asdict(sc.torsion),
                       'table': {k: v for k, v in asdict(sc.table).items() if k != 'identity'},
                       'operator_power': sc.operator.power, 'setups': self.setups},
            'faults': [asdict(f) for f in sc.faults],
            'fault_log': self.fault_log,
            'accel': asdict(sc.accel)}
        if sc.plan is not None:
            sections['plan'] = {**asdict(sc.plan), 'angles_deg': sc.plan.angles_deg()}
        return Truth(
            parameters=values, C_stand_block=p.C_stand_block, R_n=p.R_n,
            mounting_nominal_deg=tuple(sc.mounting_nominal_deg),
            stand={'gamma_deg': stand.gamma_deg, 'delta_arcsec': stand.delta_arcsec,
                   'level_arcsec': list(stand.level_arcsec),
                   'g_local_mps2': stand.g_local_mps2,
                   'chi_arcsec': float(sc.parameters['chi'])},
            known={'gamma_deg': stand.gamma_deg, 'delta_arcsec': stand.known_delta_arcsec,
                   'level_arcsec': list(stand.known_level_arcsec),
                   'g_local_mps2': stand.known_g_local_mps2},
            sections=sections)

    def stand_parameters(self) -> dict[str, Any]:
        """Return the estimator's stand parameters (docs/interface.md §2) for this scenario.

        The known (attested) stand quantities, the suggested plan and its dwell settings, and
        the attested χ (the true one), and ``chi_mode`` 'estimate' when the block stays powered
        through the re-mount (biases continuous) or 'fixed' when it is power-cycled
        (docs/method.md §3.2).
        """
        sc = self.scenario
        stand = sc.stand
        out: dict[str, Any] = {
            'gamma_deg': float(stand.gamma_deg),
            'delta_arcsec': float(stand.known_delta_arcsec),
            'g_local_mps2': float(stand.known_g_local_mps2),
            'level_arcsec': [float(v) for v in stand.known_level_arcsec],
        }
        out['chi_mode'] = 'estimate' if sc.operator.power == 'kept' else 'fixed'
        out['chi_arcsec'] = float(sc.parameters['chi'])
        if sc.plan is not None:
            out.update({'plan': sc.plan.name, 'plan_step_deg': float(sc.plan.step_deg),
                        'plan_half_range_deg': float(sc.plan.half_range_deg),
                        'settle_s': float(sc.plan.settle_s), 'dwell_s': float(sc.plan.dwell_s)})
        if sc.operator.display is not None:
            out['second_reading_tolerance_arcsec'] = float(sc.operator.display.tolerance_arcsec)
        return out

    def stand_parameter_file(self, base: Mapping[str, Any] | None = None) -> str:
        """Return `stand_parameters` (over ``base``, if given) as the estimator's parameter file.

        ``base`` holds the rest of a complete stand file (the demo's ``virtual_stand.yaml``), so
        the file written is the one every node reads and the recorder stores.

        At a display-only table it also sets the turntable driver's ``protocol`` to
        ``bacal-display/1``, so every workflow that reads this file speaks it.
        """
        text = format_parameter_file({**(base or {}), **self.stand_parameters()})
        if self.scenario.operator.display is not None:
            text += yaml.safe_dump({'turntable_driver': {'ros__parameters': {
                'protocol': DISPLAY_DIALECT}}}, sort_keys=False)
        return text
