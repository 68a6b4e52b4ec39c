"""Settings of the eye-in-hand image-moment servo (``qpservo.control.eye_in_hand``)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from qpservo.settings.base import Section


class EyeInHandSettings(Section):
    """IBVS on (x_n, y_n, a_n, alpha) [+ the plane tilt (t_x, t_y) from depth] -> camera
    twist -> joint velocity through a per-tick QP."""

    gain: float = Field(1.5, gt=0, description="feature error decays as exp(-gain t) [1/s]")
    dof: Literal["4dof", "6dof"] = Field(
        "6dof",
        description="4dof: (v_x, v_y, v_z, w_z) as the paper, w_x = w_y = 0; 6dof: also "
        "(w_x, w_y) from the target plane's tilt measured by the depth image",
    )
    interaction_at: Literal["current", "desired", "mean"] = "current"
    alpha_tol: float = Field(
        1e-2, gt=0, lt=1, description="anisotropy below which the region has no orientation"
    )
    max_speed_m_s: float = Field(0.10, gt=0, description="camera linear speed bound [m/s]")
    max_angular_speed_rad_s: float = Field(0.8, gt=0, description="nominal twist scaling [rad/s]")
    fov_margin_px: float = Field(8.0, ge=0, description="region points kept this far inside")
    fov_gamma: float = Field(2.0, gt=0, description="region-in-image barrier rate [1/s]")
    joint_position_margin_rad: float = Field(0.02, ge=0)
    joint_position_gain: float = Field(0.5, gt=0, le=1)
    joint_weight: float = Field(1e-4, ge=0, description="joint-velocity regularisation")
    joint_acceleration_rad_s2: float | None = Field(
        None,
        gt=0,
        description="when set, each command stays within one tick's reach of the last one "
        "(|qd - qd_last| <= a dt per joint, qpservo.qp.joint_acceleration_limit): the "
        "arm never realises velocities the QP did not check after a jump of the command "
        "(a re-acquired match, a restart after lost frames); None: no such row",
    )
    solver: str = "daqp"
    on_infeasible: Literal["stop", "least_violating", "raise"] = "least_violating"
    slack_weight: float = Field(1e6, gt=0)
