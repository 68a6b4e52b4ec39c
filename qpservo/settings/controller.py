"""Controller settings: gains, estimator, QP, limits, phases. Read by the controller and the phases.

Every field has a default, so a task file writes only what differs
(``controller: {gain: 0.8, estimator: {method: gradient}}``).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from qpservo.settings.base import Section


class EstimatorSettings(Section):
    """Online estimation of each camera's projection matrix ``M`` (see qpservo.model.estimator)."""

    method: Literal["rls", "gradient", "none"] = Field(
        default="rls",
        description="rls: recursive least squares on the projection error; gradient: the "
        "paper's Lyapunov term + a normalised projection-error gradient over a window; "
        "none: keep the initial guess",
    )
    # gradient method
    lyapunov_rate: float = Field(
        default=0.0, ge=0, description="rate of the paper's Lyapunov term Gamma^-1 Y^T (eq. 18/22)"
    )
    projection_rate: float = Field(
        default=0.5,
        ge=0,
        le=2.0,
        description="normalised step of the projection-error term (NLMS mu)",
    )
    window: int = Field(default=30, ge=1, description="samples kept for the projection-error term")
    min_spacing_m: float = Field(
        default=0.002, ge=0, description="a new sample enters the window after this much motion [m]"
    )
    # rls method
    prior_rel_std: float = Field(
        default=0.3, gt=0, description="RLS prior: relative std of the initial guess's parameters"
    )
    pixel_noise_px: float = Field(
        default=0.5, gt=0, description="RLS: assumed pixel noise std [px]"
    )
    forgetting: float = Field(
        default=1.0, gt=0.9, le=1.0, description="RLS forgetting factor per sample"
    )
    min_depth_m: float = Field(
        default=0.05,
        gt=0,
        description="an update that would make the depth smaller is rejected [m]",
    )


class IdentificationSettings(Section):
    """An optional identification motion before approach (qpservo.run.identification): a
    closed 3-D Lissajous curve of the peg point, rising from the start and back."""

    duration_s: float = Field(
        default=0.0, ge=0, le=30, description="length of the motion [s]; 0: no motion"
    )
    amplitude_m: float = Field(
        default=0.01,
        gt=0,
        le=0.05,
        description="A: each axis spans 2 A above the start point [m]",
    )


class ControllerSettings(Section):
    law: Literal["adaptive", "calibrated"] = "adaptive"
    gain: float = Field(default=1.0, gt=0, description="K of the nominal law [1/s] (normalised)")
    law_metric: Literal["gauss_newton", "transpose"] = Field(
        default="gauss_newton",
        description="transpose: eq. 21 as printed (slow along the stereo depth direction); "
        "gauss_newton: eq. 21 premultiplied by (sum_c D^T D / z)^-1 (same Lyapunov proof, "
        "uniform rate 'gain')",
    )
    gain_normalisation: bool = Field(
        default=True,
        description="transpose metric only: scale K by depth / mean eigenvalue of "
        "sum_c D^T D of the initial guess, "
        "so that 'gain' is a closed-loop rate [1/s]",
    )
    solver: str = Field(
        default="daqp",
        description="QP solver: 'daqp', 'quadprog', 'osqp' (direct, persistent workspace) or "
        "'qpsolvers:<name>' for any solver qpsolvers finds",
    )
    max_speed_m_s: float = Field(
        default=0.10, gt=0, description="Cartesian speed bound of the peg point [m/s]"
    )
    joint_acceleration_rad_s2: float | None = Field(
        default=None,
        gt=0,
        description="the robot's speedj acceleration [rad/s^2]: each tick's command is kept "
        "within one tick's reach of the measured joint velocity (None: the scene's, "
        "scene.accel_limit_rad_s2, filled in by the runner)",
    )
    barrier_gamma: float = Field(default=2.0, gt=0, description="CBF rate gamma [1/s]")
    fov_margin_px: float = Field(default=20.0, ge=0, description="field-of-view margin [px]")
    image_size: tuple[int, int] = Field(default=(640, 480), description="(width, height) [px]")
    on_infeasible: Literal["stop", "least_violating", "raise"] = Field(
        default="least_violating",
        description="infeasible tick: command zero ('stop'), the least-violating motion, or "
        "raise qpservo.qp.InfeasibleTick (carries the problem and the result)",
    )
    slack_weight: float = Field(default=1e6, gt=0, description="rho of the least-violating QP")
    joint_position_margin_rad: float = Field(
        default=0.02, ge=0, description="margin inside joint limits"
    )
    joint_position_gain: float = Field(
        default=0.5, gt=0, le=1, description="fraction of the distance to a joint limit per tick"
    )
    objective: Literal["task", "joint"] = Field(
        default="task",
        description="QP distance to the nominal velocity: 'task' ||J_p (qd - qd_nom)||^2 + "
        "joint_weight ||qd - qd_nom||^2 (the point keeps its direction when joints bind), "
        "'joint' ||qd - qd_nom||^2",
    )
    joint_weight: float = Field(
        default=1e-3, gt=0, description="joint-space share of the 'task' objective"
    )
    velocity_weight_regularisation: float = Field(
        default=1e-6, gt=0, description="added to the QP Hessian (keeps it positive definite)"
    )
    hold_orientation: bool = True
    yaw_servo: bool = Field(
        default=True,
        description="polygonal pegs: servo the peg's yaw about the hole's axis (the opposite "
        "of insertion_axis) onto the opening's, measured in the images "
        "(qpservo.perception.yaw); the other two rotations stay held",
    )
    yaw_gain: float = Field(default=1.5, gt=0, description="yaw servo rate [1/s]")
    yaw_rate_max_rad_s: float = Field(
        default=0.1, gt=0, description="largest commanded yaw rate [rad/s]"
    )
    peg_offset_error_m: float = Field(
        default=0.005,
        ge=0,
        description="error of the controller's guess of the peg point offset [m]",
    )
    estimator: EstimatorSettings = EstimatorSettings()
    identification: IdentificationSettings = IdentificationSettings()
    # phases
    target_margin_px: float = Field(
        default=10.0,
        ge=0,
        description="inequality-only phase: target this far inside its region [px]",
    )
    consistent_targets: bool = Field(
        default=True,
        description="replace the two views' targets by the reprojection of their triangulation "
        "with the estimated cameras (stereo-consistent targets)",
    )
    insertion_speed_m_s: float = Field(
        default=0.01, gt=0, description="insertion descent speed [m/s]"
    )
    insertion_axis: tuple[float, float, float] = Field(
        default=(0.0, 0.0, -1.0), description="insertion direction in the base frame (unit)"
    )
    insertion_depth_m: float = Field(
        default=0.03, gt=0, description="descent length of the insertion [m]"
    )
    insertion_reference: Literal["phase_start", "rim"] = Field(
        default="phase_start",
        description="where insertion_depth_m is counted from: the insertion's start, or the "
        "rim (where the peg point's image first reaches the hole point's v in both views)",
    )
    insertion_feedforward_tilt_max_rad: float = Field(
        default=0.1,
        ge=0,
        lt=1.5,
        description="above the rim, turn the descent's feed-forward by up to this angle "
        "[rad] so that the servoed u rows do not see it (it follows the line where both u "
        "stay put, from the law's interaction matrices: qpservo.control.feedforward); "
        "0: descend along insertion_axis and let the u servo catch up",
    )
    insertion_u_freeze_px: float = Field(
        default=0.0,
        ge=0,
        description="above the rim, stop servoing u once the peg point is less than this "
        "many px above the hole point in both views, and descend on along the line where "
        "both u stay put (needs insertion_feedforward_tilt_max_rad > 0): the lateral "
        "offset is then the one measured higher up, where the peg's bottom edges are not "
        "seen against the opening; 0: servo u down to the rim",
    )
    insertion_yaw_hold_px: float = Field(
        default=12.0,
        ge=0,
        description="insertion holds the yaw once the peg point is less than this many px "
        "above the hole point in both views (and below the rim): there the peg's bottom "
        "edges are seen against the opening and the image yaw is biased; 0: servo the yaw "
        "down to the rim",
    )
    insertion_below_rim: Literal["axis", "servo_u"] = Field(
        default="axis",
        description="below the rim: 'axis' descends along insertion_axis alone (the arm's "
        "kinematics keep the lateral offset of the rim crossing); 'servo_u' keeps servoing "
        "u_peg = u_hole in both views, which drags the peg along the line where both u are "
        "constant, 1-3 deg off the hole's axis (0.6-1.7 mm over 35 mm on the paper's trials)",
    )
