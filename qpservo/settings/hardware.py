"""Real-cell settings: the UR3e's address, its speed and acceleration bounds, the two cameras.

Read only by a hardware world backend (``qpservo.worlds:ur_rtde``); the simulator ignores
them. Every field has a default, so a task file without a ``hardware:`` section still loads
and ``qpservo run TASK --world ur_rtde --dry-run`` prints the plan from the defaults. A
camera's ``position_m`` / ``look_at_m`` left out are taken from the task's simulated rig
(``scene``): the rough first guess is then the rig the simulator was built with, which is
as rough as the adaptive law is meant to start from (see docs/hardware.md).

Coordinates are the robot's base frame [m] (UR base, z up); pixels as everywhere.
"""

from __future__ import annotations

import math

from pydantic import Field, field_validator

from qpservo.settings.base import Section

Vec3 = tuple[float, float, float]


class CameraDevice(Section):
    """One real camera: where OpenCV opens it and a rough guess of where it looks from."""

    source: int | str = Field(
        description="OpenCV VideoCapture source: a device index (0, 1) or a URL/path "
        "(rtsp://..., /dev/video2)"
    )
    position_m: Vec3 | None = Field(
        None, description="approximate camera centre [m] (default: the simulated rig's)"
    )
    look_at_m: Vec3 | None = Field(
        None, description="approximate point the optical axis passes through [m]"
    )
    f_px: float | None = Field(
        None, gt=0, description="approximate focal length [px] (default: from scene fovy)"
    )


class GripperSettings(Section):
    """How the gripper is driven: not at all (``none``: the operator opens it), or one
    standard digital output of the control box through ``RTDEIOInterface``."""

    kind: str = Field("none", pattern="^(none|digital_out)$")
    output: int = Field(0, ge=0, le=7, description="standard digital output [0..7]")
    closed_level: bool = Field(True, description="output level that closes the gripper")


class HardwareSettings(Section):
    """A UR3e over RTDE (``ur_rtde``) with two OpenCV cameras."""

    robot_host: str | None = Field(
        None, description="the control box's IP address or host name (required to connect)"
    )
    rtde_frequency_hz: float = Field(
        500.0, gt=0, le=500, description="RTDE rate (e-Series: up to 500 Hz)"
    )
    control_hz: float = Field(
        30.0, gt=0, le=125, description="control loop rate in wall time (camera rate) [Hz]"
    )
    max_joint_speed_rad_s: float = Field(
        1.0,
        gt=0,
        le=3.14,
        description="every speedJ command is clipped to this per joint [rad/s]",
    )
    controller_watchdog_hz: float = Field(
        10.0,
        gt=0,
        description="RTDEControlInterface.setWatchdog: the control script stops the arm "
        "when the loop has not kicked it at this rate (e.g. the process was killed)",
    )
    protective_stop_check: bool = Field(
        True, description="read the safety mode every tick; a protective stop ends the run"
    )
    cameras: dict[str, CameraDevice] = Field(
        default_factory=lambda: {"left": CameraDevice(source=0), "right": CameraDevice(source=1)}
    )
    max_grab_skew_s: float = Field(
        0.02, gt=0, description="the two grabs of a stereo pair at most this far apart [s]"
    )
    max_grab_time_s: float = Field(
        0.5, gt=0, description="a grab taking longer than this counts as failed [s]"
    )
    peg_point_offset_m: Vec3 = Field(
        (0.0, 0.0, 0.19),
        description="the tracked peg point (centre of the peg's bottom face) in the "
        "flange frame tool0 [m], measured roughly with a ruler",
    )
    urdf: str | None = Field(
        None, description="robot description (default: the package's UR3e, sim/assets)"
    )
    gripper: GripperSettings = GripperSettings()

    @field_validator("cameras")
    @classmethod
    def _two_views(cls, v: dict[str, CameraDevice]) -> dict[str, CameraDevice]:
        if set(v) != {"left", "right"}:
            raise ValueError(f"hardware.cameras needs exactly 'left' and 'right', got {sorted(v)}")
        return v

    @field_validator("peg_point_offset_m")
    @classmethod
    def _finite(cls, v: Vec3) -> Vec3:
        if not all(math.isfinite(x) for x in v):
            raise ValueError("peg_point_offset_m must be finite")
        return v
