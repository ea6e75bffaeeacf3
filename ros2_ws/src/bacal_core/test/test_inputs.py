"""Contract messages to run-logic inputs: the fields read and what is refused, by name."""

from pathlib import Path
import sys
from types import SimpleNamespace

import numpy as np

from bacal_core.run.inputs import add_imu, add_joint_state, stamp_to_ns
from bacal_core.run.logic import RunLogic
from bacal_core.run.plan import Plan
from bacal_core.run.settings import RunSettings

sys.path.insert(0, str(Path(__file__).resolve().parent))
from run_streams import NS  # noqa: E402, I100

SETTINGS = RunSettings(settle_s=5.0, dwell_s=20.0, min_windows=10, reorder_horizon_s=1.0)
SMALL_PLAN = Plan.build('thesis', step_deg=45.0, half_range_deg=45.0)


def ns_msg(**fields):
    return SimpleNamespace(**fields)


def stamp_of(t_ns):
    return ns_msg(stamp=ns_msg(sec=t_ns // NS, nanosec=t_ns % NS))


def test_message_adapters_read_the_contract_fields_and_name_what_is_wrong():
    logic = RunLogic(SETTINGS, SMALL_PLAN)
    joint = ns_msg(header=stamp_of(3 * NS + 5), name=['other', 'turntable'],
                   position=[9.0, 0.25], velocity=[])
    assert add_joint_state(logic, joint) == []
    logic.add_accel(5 * NS, [0.0, 0.0, 9.8], np.eye(3) * 1e-10)
    logic.add_angle(6 * NS, 0.5)
    assert logic.last_phi == 0.25 and logic.processed_ns == 3 * NS + 5
    missing = add_joint_state(logic, ns_msg(header=stamp_of(0), name=['x'], position=[1.0],
                                            velocity=[]))
    assert missing[0].reason == "JointState has no 'turntable' joint (names ['x'])"
    empty = add_joint_state(logic, ns_msg(header=stamp_of(0), name=['turntable'],
                                          position=[], velocity=[]))
    assert empty[0].reason == "JointState 'turntable' has no position"
    imu = ns_msg(header=stamp_of(4 * NS), linear_acceleration=ns_msg(x=0.1, y=0.2, z=9.8),
                 linear_acceleration_covariance=[-1.0] + [0.0] * 8)
    rejected = add_imu(logic, imu)
    assert 'diagonal [-1.0, 0.0, 0.0] is not > 0 (no covariance reported?)' in \
        rejected[0].reason


def test_a_stamp_is_seconds_and_nanoseconds():
    assert stamp_to_ns(stamp_of(3 * NS + 5).stamp) == 3 * NS + 5
