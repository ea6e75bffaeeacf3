"""Fixtures of the virtual-stand tests: scenario data to modify, quiet scenarios.

The process fixtures come from the bacal test plugin, ``bacal_ros.testing``.
"""

import copy
from pathlib import Path
import sys

import pytest
import yaml

from bacal_sim.scenario import parse_scenario, Scenario

# From the checkout the repository's conftest.py has registered it already (and pytest refuses
# pytest_plugins in a conftest it finds only while collecting, as for `pytest ros2_ws/src`).
if 'bacal_ros.testing' not in sys.modules:
    pytest_plugins = ['bacal_ros.testing']

SCENARIOS = Path(__file__).resolve().parents[1] / 'scenarios'


def quiet(data: dict) -> dict:
    """Switch off every error source beyond eq. 1.1/2.1 (noise, drift, transients, table)."""
    out = copy.deepcopy(data)
    out['noise'].update(white_ug_rtsec=[0.0] * 3, flicker_ug=[0.0] * 3, drift_ug_per_h=[0.0] * 3,
                        turn_on_ug=[0.0] * 3)
    out['transient']['delta_b_ss_ug'] = [0.0] * 3
    out['torsion']['enabled'] = False
    out['table'].update(e1_arcsec=0.0, e2_arcsec=0.0, position_noise_arcsec=0.0,
                        reading_noise_arcsec=0.0)
    out['accel']['clock_ppm'] = 0.0
    out['operator']['final_error_arcsec'] = 0.0
    return out


@pytest.fixture
def make_quiet():
    """Give the test :func:`quiet`."""
    return quiet


@pytest.fixture
def short_data() -> dict:
    """Give the shipped short scenario as a plain mapping (a fresh copy per test)."""
    return yaml.safe_load((SCENARIOS / 'short.yaml').read_text())


@pytest.fixture
def quiet_scenario(short_data: dict) -> Scenario:
    """Give the short scenario with every extra error source off."""
    return parse_scenario(quiet(short_data))
