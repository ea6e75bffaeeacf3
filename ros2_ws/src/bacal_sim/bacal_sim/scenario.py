"""Scenario files of the virtual stand (``bacal-scenario/1``): truth, devices, operator, faults.

A scenario fixes everything the virtual stand simulates: the block's 24 parameters in the
calibration-file naming and reporting units, the true stand quantities and what the stand's
attestation reports about them, the noise and drift of the block, the table and its angle error,
the operator and a list of injected faults. Every key is required except ``torsion`` (absent:
off), ``faults`` (absent: none) and ``plan`` (a suggestion for the estimator); unknown keys are an
error, so a typo never silently falls back to a default. The module is the one definition of
the format (dataclasses, parser and checks side by side), hence its length of about 600 lines.
"""

from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

from bacal_core.files.yamlio import load_yaml, YamlSourceError
from bacal_core.parameters import PARAMETER_NAMES
from bacal_core.run.plan import Plan as EstimatorPlan, PlanError

FORMAT = 'bacal-scenario/1'
TABLE_KINDS = ('manual', 'motorised')
POWER_MODES = ('kept', 'cycled')
TORSION_SHAPES = ('quad', 'quartic', 'threshold')
FAULT_KINDS = ('corrupt_bytes', 'drop_frames', 'link_drop', 'hang', 'bump', 'clock_stall')
DEVICES = ('accel', 'turntable')


class ScenarioError(ValueError):
    """A scenario file is malformed: the message names the key and the offending value."""


@dataclass(frozen=True)
class StandTruth:
    """True stand geometry and what the stand's attestation tells the estimator.

    Attributes
    ----------
    gamma_deg : float
        Nominal face-trace angle γ [deg].
    delta_arcsec : float
        True Δ [arcsec].
    level_arcsec : tuple of 2 float
        True λ₁, λ₂ per set-up [arcsec].
    g_local_mps2 : float
        True local gravity [m/s²].
    known_delta_arcsec, known_level_arcsec, known_g_local_mps2
        The attested / measured values handed to the estimator (same units).
    """

    gamma_deg: float
    delta_arcsec: float
    level_arcsec: tuple[float, float]
    g_local_mps2: float
    known_delta_arcsec: float
    known_level_arcsec: tuple[float, float]
    known_g_local_mps2: float


@dataclass(frozen=True)
class NoiseConfig:
    """Block noise, drift and turn-on repeatability, per channel x, y, z.

    Attributes
    ----------
    white_ug_rtsec : (3,) tuple
        White-noise density N [μg·√s]: the mean over T seconds has σ = N/√T.
    flicker_ug : (3,) tuple
        Flicker floor B [μg] of the Allan deviation (docs/method.md §6.1: σ²(T) = N²/T + B²).
    flicker_band_s : (2,) tuple
        Averaging times [s] between which the floor is flat.
    drift_ug_per_h : (3,) tuple
        Linear bias drift [μg/h] from the start of the run, continuous over set-ups.
    turn_on_ug : (3,) tuple
        Turn-on bias repeatability [μg, 1σ], drawn at every power-on.
    """

    white_ug_rtsec: tuple[float, float, float]
    flicker_ug: tuple[float, float, float]
    flicker_band_s: tuple[float, float]
    drift_ug_per_h: tuple[float, float, float]
    turn_on_ug: tuple[float, float, float]


@dataclass(frozen=True)
class TransientConfig:
    """Settling transient after each turn (docs/method.md §7.3): Δb(t) = Δb_ss (1 − e^(−t/τ)).

    Attributes
    ----------
    tau_s : float
        Time constant τ [s].
    delta_b_ss_ug : (3,) tuple
        Δb_ss [μg] for a turn of ``reference_turn_deg`` or more; smaller turns scale linearly.
    reference_turn_deg : float
        Turn size [deg] at which the full Δb_ss applies.
    """

    tau_s: float
    delta_b_ss_ug: tuple[float, float, float]
    reference_turn_deg: float


@dataclass(frozen=True)
class TorsionConfig:
    """Orientation-dependent torsion-bending truth of docs/method.md §7.2 (eq. 7.1).

    Attributes
    ----------
    enabled : bool
        Whether eq. 7.1 is applied on top of eq. 2.1.
    shape : str
        'quad', 'quartic' or 'threshold' (the function w(s)).
    b1_ug, b2_ug : (3,) tuple
        Odd and even bias changes B₁, B₂ [μg per unit OA load].
    s2_ppm : (3,) tuple
        Even scale-factor change S₂ [ppm].
    xi_arcsec : (3,) tuple
        IA cocking Ξ [arcsec per g² of OA load squared].
    """

    enabled: bool
    shape: str
    b1_ug: tuple[float, float, float]
    b2_ug: tuple[float, float, float]
    s2_ppm: tuple[float, float, float]
    xi_arcsec: tuple[float, float, float]


@dataclass(frozen=True)
class TableConfig:
    """Rotary table: kind, motion limits, angle error, identity.

    Attributes
    ----------
    kind : str
        'manual' (turned by the operator) or 'motorised' (MOVE/STOP over the protocol).
    max_rate_deg_s, accel_deg_s2 : float
        Motor rate limit [deg/s] and acceleration [deg/s²] in simulated time.
    initial_angle_deg : float
        Table reading at the start [deg].
    e1_arcsec, alpha1_deg, e2_arcsec, alpha2_deg : float
        Periodic angle error δφ = e1 sin(φ + α1) + e2 sin(2φ + α2) (docs/method.md §6.4).
    position_noise_arcsec : float
        Random reading error per stop [arcsec, 1σ], constant while the table is still.
    reading_noise_arcsec : float
        White noise of every single reading [arcsec, 1σ].
    identity : (4,) tuple of str
        MAKER, MODEL, SERIAL, FIRMWARE answered to ``*IDN?``.
    """

    kind: str
    max_rate_deg_s: float
    accel_deg_s2: float
    initial_angle_deg: float
    e1_arcsec: float
    alpha1_deg: float
    e2_arcsec: float
    alpha2_deg: float
    position_noise_arcsec: float
    reading_noise_arcsec: float
    identity: tuple[str, str, str, str]


@dataclass(frozen=True)
class AccelConfig:
    """Block electronics of ``bacal-frame/1``.

    Attributes
    ----------
    rate_hz : float
        Frame rate in device (simulated) time [Hz].
    lsb_mps2 : float
        Nominal scale [m/s² per LSB].
    range_mps2 : float
        Over-range limit per channel [m/s²]; beyond it the status bit is set and the value clipped.
    temperature_c : float
        Block temperature reported [°C].
    warmup_s : float
        Time after each power-on with the "temperature not settled" status bit [s].
    clock_ppm : float
        Rate error of the device tick against simulated time [ppm].
    """

    rate_hz: float
    lsb_mps2: float
    range_mps2: float
    temperature_c: float
    warmup_s: float
    clock_ppm: float


@dataclass(frozen=True)
class DisplayConfig:
    """A table with a display only (turntable dialect ``bacal-display/1``): the operator reads it.

    Attributes
    ----------
    read_s : float
        Time from the table set, or from the run asking for a reading, to the typed reading [s].
    resolution_arcsec : float
        Display resolution [arcsec]: what is typed is the reading rounded to it.
    tolerance_arcsec : float
        ``second_reading_tolerance_arcsec`` suggested to the estimator (``--params-out``).
    misread : tuple of int
        Which second readings (1 = the first dwell's) the operator types wrong.
    misread_arcsec : float
        How far off those are typed [arcsec].
    """

    read_s: float
    resolution_arcsec: float
    tolerance_arcsec: float
    misread: tuple[int, ...] = ()
    misread_arcsec: float = 0.0


@dataclass(frozen=True)
class OperatorConfig:
    """The simulated operator: mounting, re-mounting and turning a manual table.

    Attributes
    ----------
    mount_s : float
        Time from the start until face 1 is mounted and announced [s].
    remount_s : float
        Time the re-mount from one face to the other takes [s].
    power : str
        'kept' (block powered through the re-mount: bias continuous) or 'cycled'.
    reaction_s : float
        Delay between a new next angle and the start of the turn [s].
    turn_rate_deg_s, turn_accel_deg_s2 : float
        Human turning rate [deg/s] and acceleration [deg/s²].
    overshoot_deg : float
        Overshoot of the first turn past the target [deg].
    correction_rate_deg_s : float
        Rate of the fine correction back to the target [deg/s].
    pause_s : float
        Pause between the overshoot and the correction [s].
    final_error_arcsec : float
        Scatter of where the operator leaves the reading around the target [arcsec, 1σ].
    display : DisplayConfig or None
        The operator reads the table's display and types it (optional ``display`` section);
        None: the table has a data link.
    """

    mount_s: float
    remount_s: float
    power: str
    reaction_s: float
    turn_rate_deg_s: float
    turn_accel_deg_s2: float
    overshoot_deg: float
    correction_rate_deg_s: float
    pause_s: float
    final_error_arcsec: float
    display: DisplayConfig | None = None


@dataclass(frozen=True)
class Fault:
    """One injected fault.

    Attributes
    ----------
    kind : str
        'corrupt_bytes' (flip one byte in each of ``count`` accel frames or turntable replies),
        'drop_frames' (``count`` accel frames never sent), 'link_drop' (the device's pty closes
        for ``duration_s`` and reopens at the same path), 'hang' (the device falls silent for
        ``duration_s``: the port stays open, the block sends no frames, the table controller
        answers no command), 'bump' (the table is knocked: a damped oscillation of
        ``amplitude_arcsec`` decaying over ``duration_s``, leaving ``residual_arcsec``),
        'clock_stall' (the whole stand pauses for ``duration_s`` *wall* seconds: no ``/clock``,
        no frames, no replies; then it goes on from the same simulated time; no ``device``).
    at_s : float
        Simulated time [s] from the start, or from the start of averaging phase ``averaging``.
    device : str
        'accel' or 'turntable' ('turntable' for a bump, '' for a clock_stall).
    count : int
        Frames or replies affected (corrupt_bytes, drop_frames).
    duration_s : float
        Link-down time or bump decay time [s].
    amplitude_arcsec, residual_arcsec : float
        Bump peak and permanent displacement [arcsec].
    averaging : int
        0: ``at_s`` counts from the start; N >= 1: from the moment the virtual stand learns
        (``/bacal/run/status``) that the N-th averaging phase of the run began, so a fault
        lands inside a chosen dwell however long the graph took to start.
    """

    kind: str
    at_s: float
    device: str
    count: int = 0
    duration_s: float = 0.0
    amplitude_arcsec: float = 0.0
    residual_arcsec: float = 0.0
    averaging: int = 0


@dataclass(frozen=True)
class Plan:
    """A suggested plan, in the estimator's plan parameters (``bacal_core.run.plan``).

    Attributes
    ----------
    name : str
        'thesis' or 'time_symmetric'.
    step_deg, half_range_deg : float
        Step and half width of the ranges around 0° and 180° [deg].
    settle_s, dwell_s : float
        Stillness before averaging and averaging interval [s].
    """

    name: str
    step_deg: float
    half_range_deg: float
    settle_s: float
    dwell_s: float

    def angles_deg(self) -> list[float]:
        """Return the planned table angles of face 1 in order [deg]."""
        plan = EstimatorPlan.build(self.name, self.step_deg, self.half_range_deg)
        return [p.phi_deg for p in plan.positions if p.face == 1]


@dataclass(frozen=True)
class Scenario:
    """A complete virtual-stand scenario."""

    name: str
    parameters: Mapping[str, float]
    mounting_nominal_deg: tuple[float, float, float]
    stand: StandTruth
    noise: NoiseConfig
    transient: TransientConfig
    torsion: TorsionConfig
    table: TableConfig
    accel: AccelConfig
    operator: OperatorConfig
    faults: tuple[Fault, ...] = field(default=())
    plan: Plan | None = None


TORSION_OFF = TorsionConfig(False, 'threshold', (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                            (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


class _Section:
    """Strict reader of one mapping of the scenario: every key used once, none unknown."""

    def __init__(self, data: Any, where: str) -> None:
        if not isinstance(data, dict):
            raise ScenarioError(f'{where}: expected a mapping, got {data!r}')
        self.data = data
        self.where = where
        self.used: set[str] = set()

    def _raw(self, key: str) -> Any:
        if key not in self.data:
            raise ScenarioError(f'{self.where}.{key}: missing')
        self.used.add(key)
        return self.data[key]

    def number(self, key: str, low: float | None = None, high: float | None = None,
               positive: bool = False) -> float:
        value = self._raw(key)
        return _number(value, f'{self.where}.{key}', low, high, positive)

    def vector(self, key: str, n: int, low: float | None = None,
               positive: bool = False) -> tuple[float, ...]:
        value = self._raw(key)
        name = f'{self.where}.{key}'
        if not isinstance(value, (list, tuple)) or len(value) != n:
            raise ScenarioError(f'{name}: expected a list of {n} numbers, got {value!r}')
        return tuple(_number(v, f'{name}[{i}]', low, None, positive) for i, v in enumerate(value))

    def choice(self, key: str, options: Sequence[str]) -> str:
        value = self._raw(key)
        if value not in options:
            raise ScenarioError(f'{self.where}.{key}: {value!r} is not one of {list(options)}')
        return str(value)

    def string(self, key: str) -> str:
        value = self._raw(key)
        if not isinstance(value, str) or not value:
            raise ScenarioError(f'{self.where}.{key}: expected a non-empty string, got {value!r}')
        return value

    def flag(self, key: str) -> bool:
        value = self._raw(key)
        if not isinstance(value, bool):
            raise ScenarioError(f'{self.where}.{key}: expected true or false, got {value!r}')
        return value

    def section(self, key: str) -> '_Section':
        return _Section(self._raw(key), f'{self.where}.{key}')

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise ScenarioError(f'{self.where}: unknown key(s) {unknown}')


def _number(value: Any, name: str, low: float | None, high: float | None,
            positive: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f'{name}: expected a number, got {value!r}')
    out = float(value)
    if not math.isfinite(out):
        raise ScenarioError(f'{name}: must be finite, got {value!r}')
    if positive and out <= 0.0:
        raise ScenarioError(f'{name}: must be > 0, got {value!r}')
    if low is not None and out < low:
        raise ScenarioError(f'{name}: must be >= {low:g}, got {value!r}')
    if high is not None and out > high:
        raise ScenarioError(f'{name}: must be <= {high:g}, got {value!r}')
    return out


def _vec3(values: tuple[float, ...]) -> tuple[float, float, float]:
    return (values[0], values[1], values[2])


def _parse_block(top: _Section) -> tuple[dict[str, float], tuple[float, float, float]]:
    block = top.section('block')
    params = block.section('parameters')
    values = {name: params.number(name) for name in PARAMETER_NAMES}
    params.done()
    mounting = _vec3(block.vector('mounting_nominal_deg', 3))
    block.done()
    return values, mounting


def _parse_stand(top: _Section) -> StandTruth:
    stand = top.section('stand')
    known = top.section('known')
    gamma = stand.number('gamma_deg')
    if not 0.0 < gamma < 90.0:
        raise ScenarioError(f'scenario.stand.gamma_deg: must be inside (0, 90), got {gamma!r}')
    level = stand.vector('level_arcsec', 2)
    known_level = known.vector('level_arcsec', 2)
    out = StandTruth(
        gamma_deg=gamma, delta_arcsec=stand.number('delta_arcsec'),
        level_arcsec=(level[0], level[1]),
        g_local_mps2=stand.number('g_local_mps2', 9.7, 9.9),
        known_delta_arcsec=known.number('delta_arcsec'),
        known_level_arcsec=(known_level[0], known_level[1]),
        known_g_local_mps2=known.number('g_local_mps2', 9.7, 9.9))
    stand.done()
    known.done()
    return out


def _parse_noise(top: _Section) -> NoiseConfig:
    sec = top.section('noise')
    band = sec.vector('flicker_band_s', 2, positive=True)
    if band[1] <= band[0]:
        raise ScenarioError(f'noise.flicker_band_s: must be increasing, got {list(band)}')
    out = NoiseConfig(
        white_ug_rtsec=_vec3(sec.vector('white_ug_rtsec', 3, low=0.0)),
        flicker_ug=_vec3(sec.vector('flicker_ug', 3, low=0.0)),
        flicker_band_s=(band[0], band[1]),
        drift_ug_per_h=_vec3(sec.vector('drift_ug_per_h', 3)),
        turn_on_ug=_vec3(sec.vector('turn_on_ug', 3, low=0.0)))
    sec.done()
    return out


def _parse_transient(top: _Section) -> TransientConfig:
    sec = top.section('transient')
    out = TransientConfig(tau_s=sec.number('tau_s', positive=True),
                          delta_b_ss_ug=_vec3(sec.vector('delta_b_ss_ug', 3)),
                          reference_turn_deg=sec.number('reference_turn_deg', positive=True))
    sec.done()
    return out


def _parse_torsion(top: _Section) -> TorsionConfig:
    if 'torsion' not in top.data:
        return TORSION_OFF
    sec = top.section('torsion')
    out = TorsionConfig(enabled=sec.flag('enabled'), shape=sec.choice('shape', TORSION_SHAPES),
                        b1_ug=_vec3(sec.vector('b1_ug', 3)), b2_ug=_vec3(sec.vector('b2_ug', 3)),
                        s2_ppm=_vec3(sec.vector('s2_ppm', 3)),
                        xi_arcsec=_vec3(sec.vector('xi_arcsec', 3)))
    sec.done()
    return out


def _parse_table(top: _Section) -> TableConfig:
    sec = top.section('table')
    identity = sec._raw('identity')
    if (not isinstance(identity, list) or len(identity) != 4
            or not all(isinstance(s, str) and s and ',' not in s and '\n' not in s
                       for s in identity)):
        raise ScenarioError('table.identity: expected 4 non-empty strings without commas, '
                            f'got {identity!r}')
    out = TableConfig(
        kind=sec.choice('kind', TABLE_KINDS),
        max_rate_deg_s=sec.number('max_rate_deg_s', positive=True),
        accel_deg_s2=sec.number('accel_deg_s2', positive=True),
        initial_angle_deg=sec.number('initial_angle_deg', -360.0, 360.0),
        e1_arcsec=sec.number('e1_arcsec', low=0.0), alpha1_deg=sec.number('alpha1_deg'),
        e2_arcsec=sec.number('e2_arcsec', low=0.0), alpha2_deg=sec.number('alpha2_deg'),
        position_noise_arcsec=sec.number('position_noise_arcsec', low=0.0),
        reading_noise_arcsec=sec.number('reading_noise_arcsec', low=0.0),
        identity=(identity[0], identity[1], identity[2], identity[3]))
    sec.done()
    return out


def _parse_accel(top: _Section) -> AccelConfig:
    sec = top.section('accel')
    out = AccelConfig(rate_hz=sec.number('rate_hz', 1.0, 10000.0),
                      lsb_mps2=sec.number('lsb_mps2', positive=True),
                      range_mps2=sec.number('range_mps2', positive=True),
                      temperature_c=sec.number('temperature_c', -300.0, 300.0),
                      warmup_s=sec.number('warmup_s', low=0.0),
                      clock_ppm=sec.number('clock_ppm', -1000.0, 1000.0))
    if out.range_mps2 / out.lsb_mps2 >= 2.0 ** 31:
        raise ScenarioError(f'accel.range_mps2: {out.range_mps2!r} does not fit int32 at '
                            f'lsb_mps2 {out.lsb_mps2!r}')
    sec.done()
    return out


def _parse_operator(top: _Section) -> OperatorConfig:
    sec = top.section('operator')
    out = OperatorConfig(
        mount_s=sec.number('mount_s', low=0.0), remount_s=sec.number('remount_s', low=0.0),
        power=sec.choice('power', POWER_MODES), reaction_s=sec.number('reaction_s', low=0.0),
        turn_rate_deg_s=sec.number('turn_rate_deg_s', positive=True),
        turn_accel_deg_s2=sec.number('turn_accel_deg_s2', positive=True),
        overshoot_deg=sec.number('overshoot_deg', low=0.0),
        correction_rate_deg_s=sec.number('correction_rate_deg_s', positive=True),
        pause_s=sec.number('pause_s', low=0.0),
        final_error_arcsec=sec.number('final_error_arcsec', low=0.0),
        display=_parse_display(sec) if 'display' in sec.data else None)
    sec.done()
    return out


def _parse_display(operator: _Section) -> DisplayConfig:
    sec = operator.section('display')
    misread = sec.data.get('misread', [])
    sec.used.add('misread')
    if not isinstance(misread, list) or not all(
            isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in misread):
        raise ScenarioError(f'{sec.where}.misread: expected a list of second-reading numbers '
                            f'>= 1, got {misread!r}')
    out = DisplayConfig(read_s=sec.number('read_s', low=0.0),
                        resolution_arcsec=sec.number('resolution_arcsec', positive=True),
                        tolerance_arcsec=sec.number('tolerance_arcsec', positive=True),
                        misread=tuple(misread),
                        misread_arcsec=(sec.number('misread_arcsec')
                                        if misread or 'misread_arcsec' in sec.data else 0.0))
    sec.done()
    return out


def _parse_fault(data: Any, where: str) -> Fault:
    sec = _Section(data, where)
    kind = sec.choice('kind', FAULT_KINDS)
    at_s = sec.number('at_s', low=0.0)
    if kind == 'clock_stall':
        if isinstance(data, dict) and 'device' in data:
            raise ScenarioError(f'{where}.device: a clock_stall pauses the whole stand, give no '
                                f'device (got {data["device"]!r})')
        device = ''
    else:
        device = sec.choice('device', DEVICES)
    averaging = 0
    if isinstance(data, dict) and 'averaging' in data:
        value = sec.number('averaging', 1.0)
        if value != int(value):
            raise ScenarioError(f'{where}.averaging: expected an integer >= 1 (the averaging '
                                f'phase the time counts from), got {value!r}')
        averaging = int(value)
    fault = Fault(kind=kind, at_s=at_s, device=device, averaging=averaging)
    if kind in ('corrupt_bytes', 'drop_frames'):
        count = sec.number('count', 1.0)
        if count != int(count):
            raise ScenarioError(f'{where}.count: expected an integer, got {count!r}')
        if kind == 'drop_frames' and device != 'accel':
            raise ScenarioError(f'{where}.device: drop_frames applies to accel, got {device!r}')
        fault = Fault(kind, at_s, device, count=int(count), averaging=averaging)
    elif kind in ('link_drop', 'hang', 'clock_stall'):
        fault = Fault(kind, at_s, device, duration_s=sec.number('duration_s', positive=True),
                      averaging=averaging)
    else:
        if device != 'turntable':
            raise ScenarioError(f'{where}.device: a bump hits the turntable, got {device!r}')
        fault = Fault(kind, at_s, device, duration_s=sec.number('duration_s', positive=True),
                      amplitude_arcsec=sec.number('amplitude_arcsec'),
                      residual_arcsec=sec.number('residual_arcsec'), averaging=averaging)
    sec.done()
    return fault


def _parse_plan(top: _Section) -> Plan | None:
    if 'plan' not in top.data:
        return None
    sec = top.section('plan')
    out = Plan(name=sec.string('name'), step_deg=sec.number('step_deg', positive=True),
               half_range_deg=sec.number('half_range_deg', positive=True),
               settle_s=sec.number('settle_s', low=0.0),
               dwell_s=sec.number('dwell_s', positive=True))
    sec.done()
    try:
        out.angles_deg()
    except PlanError as exc:
        raise ScenarioError(f'scenario.plan: {exc}') from None
    return out


def parse_scenario(data: Any) -> Scenario:
    """Build a :class:`Scenario` from the parsed YAML mapping.

    Raises
    ------
    ScenarioError
        On a missing, unknown or out-of-range key; the message names it and its value.
    """
    top = _Section(data, 'scenario')
    fmt = top.string('format')
    if fmt != FORMAT:
        raise ScenarioError(f'scenario.format: expected {FORMAT!r}, got {fmt!r}')
    name = top.string('name')
    parameters, mounting = _parse_block(top)
    faults_raw = top.data.get('faults', [])
    top.used.add('faults')
    if not isinstance(faults_raw, list):
        raise ScenarioError(f'scenario.faults: expected a list, got {faults_raw!r}')
    scenario = Scenario(
        name=name, parameters=parameters, mounting_nominal_deg=mounting,
        stand=_parse_stand(top), noise=_parse_noise(top), transient=_parse_transient(top),
        torsion=_parse_torsion(top), table=_parse_table(top), accel=_parse_accel(top),
        operator=_parse_operator(top),
        faults=tuple(sorted((_parse_fault(f, f'scenario.faults[{i}]')
                             for i, f in enumerate(faults_raw)), key=lambda f: f.at_s)),
        plan=_parse_plan(top))
    top.done()
    return scenario


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (path or text, `bacal_core.files.yamlio.read_source`).

    Raises
    ------
    ScenarioError
        If the file cannot be read or parsed, or on any invalid key (named in the message).
    """
    text = isinstance(path, str) and '\n' in path  # the source rule of read_source
    try:
        data, name = load_yaml(path, 'scenario')
    except YamlSourceError as exc:
        raise ScenarioError(str(exc) if text else f'scenario {exc}') from exc
    try:
        return parse_scenario(data)
    except ScenarioError as exc:
        raise ScenarioError(f'{name}: {exc}' if text else f'scenario {name}: {exc}') from exc
