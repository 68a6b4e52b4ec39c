"""The limits every servo keeps: joint speeds, joint positions, the tool point's speed."""

from __future__ import annotations

from typing import Any

from qpservo.qp.cartesian_speed import CartesianSpeed
from qpservo.qp.joint_position_limit import JointPositionLimit
from qpservo.qp.joint_velocity_limit import JointVelocityLimit
from qpservo.qp.types import Provider


def robot_limits(model: Any, settings: Any) -> list[Provider]:
    """``model`` has ``q_min``, ``q_max``, ``qd_max`` (dof,); ``settings`` has
    ``joint_position_margin_rad``, ``joint_position_gain`` and ``max_speed_m_s``."""
    return [
        JointVelocityLimit(model.qd_max),
        JointPositionLimit(
            model.q_min,
            model.q_max,
            margin_rad=settings.joint_position_margin_rad,
            gain=settings.joint_position_gain,
        ),
        CartesianSpeed(settings.max_speed_m_s),
    ]
