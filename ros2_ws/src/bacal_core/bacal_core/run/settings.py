"""Dwell detection and acceptance settings of the run logic (`RunLogic`), checked on creation.

The stand parameter file carries them (``run`` group of `bacal_core.run.config.PARAMETERS`).
"""

from dataclasses import dataclass
import math


class RunSettingsError(ValueError):
    """A run setting out of its range; the message names the setting and the value."""


@dataclass(frozen=True)
class RunSettings:
    """
    Dwell detection and acceptance settings.

    Attributes
    ----------
    settle_s, dwell_s : float
        Settling time and averaging interval [s].
    still_tolerance_arcsec : float
        Half width of the band around the first still reading the table must stay in [arcsec].
    still_velocity_arcsec_s : float
        Largest |φ̇| counted as still [arcsec/s]; readings without a velocity skip this test.
    max_angle_gap_s : float
        Largest gap between table readings inside an averaging interval [s], or the fraction
        ``1 - min_coverage`` of ``dwell_s`` when that is longer (see `bacal_core.run.logic`).
    min_windows : int
        Fewest accelerometer windows a dwell may average (≥ 2).
    min_coverage : float
        Smallest fraction of ``dwell_s`` the averaged windows must span, in (0, 1].
    variance_alpha : float
        Two-sided false-rejection probability of the window-variance test per channel.
    reorder_horizon_s : float
        How far both data streams must be past an event before it is processed [s].
    plan_tolerance_deg : float
        Largest distance of a dwell's angle from a planned angle to count for it [deg].
    second_reading_tolerance_arcsec : float
        Table read by the operator (``bacal-display/1``): a dwell waits after its averaging for
        the operator's second reading and is rejected when it differs from the first by more
        than this [arcsec]; 0: a table with a data link, no second reading.
    """

    settle_s: float = 60.0
    dwell_s: float = 200.0
    still_tolerance_arcsec: float = 5.0
    still_velocity_arcsec_s: float = 10.0
    max_angle_gap_s: float = 5.0
    min_windows: int = 10
    min_coverage: float = 0.9
    variance_alpha: float = 1e-4
    reorder_horizon_s: float = 1.0
    plan_tolerance_deg: float = 1.0
    second_reading_tolerance_arcsec: float = 0.0

    def __post_init__(self) -> None:
        positive = ('dwell_s', 'still_tolerance_arcsec', 'still_velocity_arcsec_s',
                    'max_angle_gap_s', 'plan_tolerance_deg')
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise RunSettingsError(f'{name} must be a finite number > 0, got {value!r}')
        for name in ('settle_s', 'reorder_horizon_s', 'second_reading_tolerance_arcsec'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise RunSettingsError(f'{name} must be a finite number >= 0, got {value!r}')
        if not (isinstance(self.min_windows, int) and self.min_windows >= 2):
            raise RunSettingsError(f'min_windows must be an integer >= 2, got '
                                   f'{self.min_windows!r}')
        if not (0.0 < self.min_coverage <= 1.0):
            raise RunSettingsError(f'min_coverage must be in (0, 1], got {self.min_coverage!r}')
        if not (0.0 < self.variance_alpha < 1.0):
            raise RunSettingsError(f'variance_alpha must be in (0, 1), got '
                                   f'{self.variance_alpha!r}')
