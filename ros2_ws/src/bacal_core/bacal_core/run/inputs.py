"""Contract messages to run-logic inputs: the fields of docs/interface.md §1, read one way.

The estimator node (live ``sensor_msgs`` messages) and replay (messages decoded from a
recording) both hand their table and accelerometer messages to `add_joint_state` and
`add_imu`, which read the contract fields and call the logic's plain-value inputs. Messages are
duck-typed (any object with the fields), so this module imports no message package.
"""

import math
from typing import Any

from bacal_core.run.logic import Event, NS, RunLogic

#: The JointState entry of the table (``name: ["turntable"]``).
TABLE_JOINT = 'turntable'


def stamp_to_ns(stamp: Any) -> int:
    """Return a ``builtin_interfaces/Time`` (any object with ``sec``, ``nanosec``) in ns."""
    return int(stamp.sec) * NS + int(stamp.nanosec)


def add_joint_state(logic: RunLogic, msg: Any, joint: str = TABLE_JOINT) -> list[Event]:
    """Add a ``sensor_msgs/JointState`` of the table: φ [rad] and φ̇ [rad/s] of ``joint``."""
    names = list(msg.name)
    if joint not in names:
        return logic.reject_input('angle', f'JointState has no {joint!r} joint (names {names})')
    i = names.index(joint)
    if len(msg.position) <= i:
        return logic.reject_input('angle', f'JointState {joint!r} has no position')
    velocity = float(msg.velocity[i]) if len(msg.velocity) > i else math.nan
    return logic.add_angle(stamp_to_ns(msg.header.stamp), float(msg.position[i]), velocity)


def add_imu(logic: RunLogic, msg: Any, frame_id: str | None = None) -> list[Event]:
    """
    Add a ``sensor_msgs/Imu`` window: mean y [m/s²] and its row-major covariance.

    Parameters
    ----------
    logic : RunLogic
        Where the window goes.
    msg : sensor_msgs/Imu
        The window (duck-typed).
    frame_id : str, optional
        The block frame id the data must carry (``header.frame_id``, the accelerometer driver's
        ``frame_id``); a window in another frame is rejected, naming both. None: not checked.
    """
    if frame_id is not None and msg.header.frame_id != frame_id:
        return logic.reject_input('accel', f'Imu header.frame_id {msg.header.frame_id!r} is not '
                                  f'the block frame {frame_id!r}')
    a = msg.linear_acceleration
    return logic.add_accel(stamp_to_ns(msg.header.stamp), [a.x, a.y, a.z],
                           list(msg.linear_acceleration_covariance))
