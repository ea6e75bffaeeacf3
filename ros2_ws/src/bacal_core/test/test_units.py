"""Units: the constants and the scale of each reporting unit (docs/DESIGN.md section 2)."""

import math

import pytest

from bacal_core.units import ARCSEC, G0, HOUR, PPM, UG, UNIT_SCALE


def test_constants():
    assert G0 == 9.80665
    assert ARCSEC == pytest.approx(4.8481368e-6, rel=1e-7)
    assert ARCSEC == math.pi / 648000


def test_unit_scales():
    assert UNIT_SCALE == {'ug': UG, 'ppm': PPM, 'arcsec': ARCSEC, 'ug/g2': UG, 'ug/h': UG / HOUR}
