"""A run's dwells to its calibration file: the one path the estimator node and replay share.

`calibrate_run` takes the dwell records the run logic made, the ones chosen for the estimate
and the parameters in effect, and returns the calibration with its ``bacal-calibration/1``
text, the provenance written the same way for a live run and a replay: where the run came
from (given by the caller), then the dwell counts, λ (and its history), the block frame id, plan
and the dwell noise model (`method.noise.weigh`: the white noise pooled over the dwells and the
flicker floor, from the stand file or estimated from the run), which weighs the dwells.
The plan is checked here (each planned position needs an accepted dwell among those used), so
the live run and the replay judge completeness alike; `NOT_ACCEPTED_EXIT` is the exit status
every command ends with when the calibration it wrote was not accepted.
"""

from dataclasses import dataclass
import math
from typing import Any, Mapping, Sequence

from bacal_core.files.calfile import CalibrationFileError, read_calibration
from bacal_core.method.noise import weigh
from bacal_core.pipeline import calibrate, CalibrationResult
from bacal_core.run.config import StandConfig
from bacal_core.run.dwell import RunData
from bacal_core.run.plan import PlanProgress
from bacal_core.run.records import DwellRecord


#: Exit status of ``replay``, ``run`` and ``demo`` for a calibration written but not accepted.
NOT_ACCEPTED_EXIT = 5


def not_accepted_line(reasons: Sequence[str]) -> str:
    """Return the one stderr line that names why a written calibration was not accepted."""
    return 'calibration written but NOT ACCEPTED: ' + '; '.join(reasons)


def not_accepted_reasons(text: str) -> list[str]:
    """Return why the calibration file ``text`` is not accepted; empty when it is accepted."""
    try:
        calibration = read_calibration(text)
    except CalibrationFileError as exc:
        return [f'the calibration file is unreadable: {exc}']
    return [] if calibration.accepted else calibration.reasons


@dataclass(frozen=True)
class CalibratedRun:
    """A calibration and its file text."""

    result: CalibrationResult
    text: str

    @property
    def accepted(self) -> bool:
        """Return whether `pipeline.Verdict` accepted the calibration."""
        return self.result.verdict.passed


def plan_missing(config: StandConfig, selected: Sequence[DwellRecord]) -> list[str]:
    """Return the planned positions without a dwell among ``selected`` (``'face 2 at 45°'``)."""
    progress = PlanProgress(config.plan(), math.radians(config['plan_tolerance_deg']))
    for record in selected:
        index = progress.match(record.face, record.phi)
        if index is not None:
            progress.mark(index)
    return [f'face {p.face} at {p.phi_deg:g}°'
            for p, done in zip(progress.plan.positions, progress.done) if not done]


def calibrate_run(config: StandConfig, records: Sequence[DwellRecord],
                  selected: Sequence[DwellRecord], source: Mapping[str, Any],
                  level_history: Sequence[Mapping[str, Any]] | None = None,
                  extra: Mapping[str, Any] | None = None) -> CalibratedRun:
    """
    Estimate the calibration from the selected dwells of a run.

    Parameters
    ----------
    config : StandConfig
        Parameters in effect: stand quantities, plan, model options and priors.
    records : sequence of DwellRecord
        Every dwell record of the run, accepted and rejected (counted in the provenance).
    selected : sequence of DwellRecord
        The accepted records the estimate uses, in acquisition order.
    source : mapping
        Provenance keys that say where the run came from (``source``, ``node``/``recording``,
        ...); they come first in the file's ``provenance`` section.
    level_history : sequence of mapping, optional
        Each ``level_arcsec`` set during the run (``stamp_ns``, ``level_arcsec``).
    extra : mapping, optional
        Provenance keys written last (``recording_warnings``).

    Returns
    -------
    CalibratedRun
        The calibration and its file text.

    Raises
    ------
    ValueError
        The method cannot estimate from these dwells (a face without dwells, ...).
    """
    provenance: dict[str, Any] = {
        **source, 'dwells_used': len(selected),
        'dwells_rejected': sum(1 for r in records if not r.accepted),
        'level_arcsec': list(config['level_arcsec'])}
    if level_history is not None:
        provenance['level_history'] = [dict(entry) for entry in level_history]
    provenance['frame_id'] = config['frame_id']
    run = RunData(dwells=[r.to_dwell() for r in selected], stand=config.stand(),
                  metadata={'plan': config['plan']})
    run, noise = weigh(run, config['sigma_phi_arcsec'], config['drift'],
                       config['noise_floor_ug'])
    provenance.update({'plan': config['plan'], **noise, **(extra or {})})
    result = calibrate(run, config.options(), config.priors(), provenance,
                       plan_missing=plan_missing(config, selected))
    return CalibratedRun(result, result.to_yaml())
