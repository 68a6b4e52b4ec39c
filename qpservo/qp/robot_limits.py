"""The limits every servo keeps: joint speeds, joint positions, the tool point's speed,
and (when the settings name the robot's acceleration) one tick's reach of the joints."""

from __future__ import annotations

from typing import Any

from qpservo.qp.cartesian_speed import CartesianSpeed
from qpservo.qp.joint_acceleration_limit import JointAccelerationLimit
from qpservo.qp.joint_position_limit import JointPositionLimit
from qpservo.qp.joint_velocity_limit import JointVelocityLimit
from qpservo.qp.types import Provider


def robot_limits(model: Any, settings: Any) -> list[Provider]:
    """``model`` has ``q_min``, ``q_max``, ``qd_max`` (dof,); ``settings`` has
    ``joint_position_margin_rad``, ``joint_position_gain``, ``max_speed_m_s`` and,
    optionally, ``joint_acceleration_rad_s2`` (None or absent: no acceleration row)."""
    limits: list[Provider] = [
        JointVelocityLimit(model.qd_max),
        JointPositionLimit(
            model.q_min,
            model.q_max,
            margin_rad=settings.joint_position_margin_rad,
            gain=settings.joint_position_gain,
        ),
        CartesianSpeed(settings.max_speed_m_s),
    ]
    a_max = getattr(settings, "joint_acceleration_rad_s2", None)
    if a_max is not None:
        limits.append(JointAccelerationLimit(a_max, model.qd_max))
    return limits
