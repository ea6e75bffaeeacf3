"""Plottable monitoring of a run: named number vectors for progress, dwells and estimates.

The estimator node publishes each `Series` as a ``sensor_msgs/JointState`` (docs/DESIGN.md §5):
``name`` = `Series.names`, ``position`` = `Series.values`, ``effort`` = `Series.sigmas` (the 1σ
of each value in its unit, empty when none), ``header.stamp`` = `Series.stamp_ns`. The names and
their order are fixed by this module, so a plot addresses ``/topic.position[i]`` by the index of
its name here (the names travel in every message for the reader):

- `progress`: positions done and planned, the mounted and requested face, the countdown of the
  settling and of the averaging phase, the time to the end of the plan, dwell and estimate
  counts (`PROGRESS_NAMES`);
- `dwell_stats`: each accepted dwell's mean output and the 1σ of that mean per channel, m/s²;
- `residuals`: after each estimate, the residual of every dwell on one channel, μg, with the
  dwell's 1σ (labels `dwell_label`);
- `fit`: χ², its degrees of freedom and 99 % limit, dwell counts, convergence, the verdict and
  whether the estimate is the final one (`FIT_NAMES`);
- `parameters`: every estimated parameter in its reporting unit with its total 1σ, as in the
  calibration file.

Interim estimates (`interim_due`, `interim_estimate`) are made as soon as the accepted dwells
determine one: the solver needs `MIN_DISTINCT_ANGLES` (5) distinct table angles on each face
(a degree-2 trigonometric polynomial per channel has 5 coefficients), so the first interim
estimate follows the fifth accepted dwell of face 2 and one more follows each accepted dwell
after it. They use the calibration pipeline exactly as the final estimate does, and touch
nothing the final estimate reads.

Pure module: no rclpy, no clock (stamps are arguments).
"""

from dataclasses import dataclass
import math
from typing import Mapping, Sequence

import numpy as np

from bacal_core.method.noise import weigh
from bacal_core.method.solver import DISTINCT_ANGLE_TOL, MIN_DISTINCT_ANGLES
from bacal_core.pipeline import calibrate, CalibrationResult
from bacal_core.run.config import StandConfig
from bacal_core.run.dwell import RunData
from bacal_core.run.plan import FACES
from bacal_core.run.records import DwellRecord
from bacal_core.run.status import RunStatus

NS = 1_000_000_000
#: Channel names of the dwell and residual vectors, in block axis order.
CHANNELS = ('x', 'y', 'z')
#: `progress` names; the countdowns are NaN outside their phase, counts NaN before they exist.
PROGRESS_NAMES = ('positions_done', 'positions_total', 'face1_done', 'face1_total',
                  'face2_done', 'face2_total', 'face', 'face_request', 'settling_left_s',
                  'averaging_left_s', 'eta_s', 'dwells_accepted', 'dwells_rejected',
                  'estimates')
#: `fit` names; ``converged``, ``passed`` and ``final`` are 1.0 or 0.0.
FIT_NAMES = ('chi2', 'dof', 'chi2_limit_99', 'p_value', 'dwells', 'dwells_face1',
             'dwells_face2', 'converged', 'passed', 'final', 'compute_s')


@dataclass(frozen=True)
class Series:
    """
    One monitoring message: named values with their 1σ.

    Attributes
    ----------
    names : tuple of str
        What each value is.
    values : tuple of float
        One per name (NaN when unknown), in the unit the topic documents.
    sigmas : tuple of float
        1σ of each value in the same unit, or empty when the values have none.
    stamp_ns : int
        Time the values refer to [ns, the node's clock].
    frame_id : str
        ``block`` for vectors over the block's channels, else ''.
    """

    names: tuple[str, ...]
    values: tuple[float, ...]
    sigmas: tuple[float, ...] = ()
    stamp_ns: int = 0
    frame_id: str = ''

    def __post_init__(self) -> None:
        if len(self.values) != len(self.names):
            raise ValueError(f'Series: {len(self.values)} values for {len(self.names)} names')
        if self.sigmas and len(self.sigmas) != len(self.names):
            raise ValueError(f'Series: {len(self.sigmas)} sigmas for {len(self.names)} names')

    def as_dict(self) -> dict[str, float]:
        """Return name → value."""
        return dict(zip(self.names, self.values))


def _number(value: float | int | None) -> float:
    return math.nan if value is None else float(value)


def progress(status: RunStatus, stamp_ns: int) -> Series:
    """
    Return the progress of a run as `PROGRESS_NAMES` values.

    Parameters
    ----------
    status : RunStatus
        The run status the node publishes (with its ``estimates``).
    stamp_ns : int
        Time of the status [ns].
    """
    countdown = _number(status.dwell_countdown_s)
    values = (status.positions_done, status.positions_total,
              status.done.get(1, 0), status.total.get(1, 0),
              status.done.get(2, 0), status.total.get(2, 0),
              status.face, _number(status.face_request),
              countdown if status.state == 'settling' else math.nan,
              countdown if status.state == 'averaging' else math.nan,
              _number(status.eta_s), _number(status.accepted), _number(status.rejected),
              _number(status.estimates))
    return Series(PROGRESS_NAMES, tuple(float(v) for v in values), stamp_ns=stamp_ns)


def dwell_stats(record: DwellRecord, frame_id: str) -> Series | None:
    """
    Return an accepted dwell's mean output and the 1σ of that mean per channel, m/s².

    The stamp is the end of the averaged span, the frame ``frame_id`` (the block frame the
    windows came in). None for a rejected dwell (it has no mean).
    """
    if not record.accepted or record.y is None or record.cov is None:
        return None
    sigma = np.sqrt(np.diag(np.asarray(record.cov, dtype=float)))
    return Series(CHANNELS, tuple(float(v) for v in record.y),
                  tuple(float(s) for s in sigma), round(record.t_end * NS), frame_id)


def dwell_label(face: int, phi: float) -> str:
    """Return the label of a dwell in the residual vectors: ``face1 -45.000deg``."""
    return f'face{face} {math.degrees(phi):+.3f}deg'


def residuals(result: CalibrationResult, channel: str, stamp_ns: int, frame_id: str) -> Series:
    """
    Return the residual y − h of every dwell of an estimate on one channel, μg.

    Parameters
    ----------
    result : CalibrationResult
        The estimate (its dwells in run order).
    channel : str
        One of `CHANNELS`.
    stamp_ns : int
        Time of the estimate [ns].
    frame_id : str
        The block frame id of the outputs.

    Returns
    -------
    Series
        Names `dwell_label` per dwell, values the residuals, sigmas the 1σ of each dwell's
        residual (√ of the noise covariance the estimate weighed it by), μg.
    """
    k = CHANNELS.index(channel)
    d = result.diagnostics
    noise = np.linalg.inv(np.asarray(result.estimate.noise_weights, dtype=float))
    sigma = np.sqrt(np.einsum('kii->ki', noise))[:, k]
    names = tuple(dwell_label(int(f), float(p)) for f, p in zip(d.face, d.phi))
    return Series(names, tuple(float(v) for v in d.residuals_ug[:, k]),
                  tuple(float(s) for s in sigma), stamp_ns, frame_id)


def fit(result: CalibrationResult, final: bool, compute_s: float, stamp_ns: int) -> Series:
    """
    Return the fit statistics of an estimate as `FIT_NAMES` values.

    Parameters
    ----------
    result : CalibrationResult
    final : bool
        True for the estimate whose calibration file is published, False for an interim one.
    compute_s : float
        Wall time the estimate took [s].
    stamp_ns : int
        Time of the estimate [ns].
    """
    d = result.diagnostics
    per_face = [sum(1 for x in result.run.dwells if x.face == j) for j in FACES]
    values = (d.chi2, d.dof, d.chi2_limit, d.p_value, len(result.run.dwells), *per_face,
              result.estimate.converged, result.verdict.passed, final, compute_s)
    return Series(FIT_NAMES, tuple(float(v) for v in values), stamp_ns=stamp_ns)


def parameters(result: CalibrationResult, stamp_ns: int) -> Series:
    """Return every estimated parameter, in reporting units, with its total 1σ (file order)."""
    return Series(tuple(result.names), tuple(float(v) for v in result.value),
                  tuple(float(s) for s in result.sigma), stamp_ns)


def estimate_series(result: CalibrationResult, final: bool, compute_s: float,
                    stamp_ns: int, frame_id: str) -> Mapping[str, Series]:
    """Return every series of one estimate: ``fit``, ``parameters`` and ``residuals_<ch>``.

    The residual series are in ``frame_id``, the block frame id.
    """
    out = {'fit': fit(result, final, compute_s, stamp_ns),
           'parameters': parameters(result, stamp_ns)}
    for ch in CHANNELS:
        out[f'residuals_{ch}'] = residuals(result, ch, stamp_ns, frame_id)
    return out


def distinct_angles(records: Sequence[DwellRecord], face: int) -> int:
    """Return how many distinct table angles the accepted dwells of ``face`` have.

    Counted as the solver counts them: wrapped to ±π, equal within `DISTINCT_ANGLE_TOL`.
    """
    phi = np.array([r.phi for r in records if r.accepted and r.face == face], dtype=float)
    if phi.size == 0:
        return 0
    return int(np.unique(np.round(np.angle(np.exp(1j * phi)) / DISTINCT_ANGLE_TOL)).size)


def interim_due(records: Sequence[DwellRecord]) -> bool:
    """Tell whether the accepted dwells determine an estimate (the solver's minimum).

    That is `MIN_DISTINCT_ANGLES` distinct table angles on every face.
    """
    return all(distinct_angles(records, j) >= MIN_DISTINCT_ANGLES for j in FACES)


def interim_estimate(config: StandConfig, selected: Sequence[DwellRecord]) -> CalibrationResult:
    """
    Estimate from the dwells accepted so far, as the final estimate does (no file text).

    Parameters
    ----------
    config : StandConfig
        Parameters in effect.
    selected : sequence of DwellRecord
        Accepted records, acquisition order.

    Raises
    ------
    ValueError
        The method cannot estimate from these dwells.
    """
    run = RunData(dwells=[r.to_dwell() for r in selected], stand=config.stand(),
                  metadata={'plan': config['plan']})
    run, _ = weigh(run, config['sigma_phi_arcsec'], config['drift'], config['noise_floor_ug'])
    return calibrate(run, config.options(), config.priors(), {'source': 'interim'})
