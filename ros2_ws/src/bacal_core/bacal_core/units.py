"""Physical constants and the scale of each reporting unit (docs/DESIGN.md section 2).

Internally accelerations are in units of g0 (biases too), scale errors are dimensionless,
angles are in rad and nonlinearities in 1/g0. Reporting units are ug, ppm, arcsec, ug/g2 and
ug/h; which parameter is reported in which unit is `bacal_core.parameters`.
"""

import math

#: Standard gravity, m/s^2 (exact).
G0 = 9.80665
#: One arcsecond in rad.
ARCSEC = math.pi / (180.0 * 3600.0)
#: One micro-g in internal acceleration units (g0).
UG = 1e-6
#: One part per million, dimensionless.
PPM = 1e-6
#: One hour in seconds.
HOUR = 3600.0

#: Internal value of one reporting unit: internal = report * UNIT_SCALE[unit].
UNIT_SCALE: dict[str, float] = {
    'ug': UG,
    'ppm': PPM,
    'arcsec': ARCSEC,
    'ug/g2': UG,
    'ug/h': UG / HOUR,
}
