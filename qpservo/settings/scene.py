"""Simulated-world settings: cameras, lights, physics, trials. Read by the simulated world.

qpservo only carries these as data for the world backend; the controller never reads them.
Coordinates are the robot's base frame (UR DH base, z up); the table top is z = 0.
"""

from __future__ import annotations

import math

from pydantic import Field, model_validator

from qpservo.settings.base import Section
from qpservo.settings.lighting import LightingSettings

Vec3 = tuple[float, float, float]


class CameraSettings(Section):
    """Both cameras' intrinsics (ideal pinhole, square pixels, centred principal point)."""

    width: int = Field(640, gt=0, le=4096)
    height: int = Field(480, gt=0, le=4096)
    fovy_deg: float = Field(40.0, gt=0, lt=180, description="vertical field of view [deg]")


class LightSettings(Section):
    """One directional light. ``direction`` points from the light into the scene."""

    direction: Vec3 = (0.0, 0.3, -1.0)
    intensity: float = Field(0.8, ge=0, description="diffuse intensity (0..1 per channel)")
    castshadow: bool = False


class TrialSettings(Section):
    """A fixed start: hole position on the table and the robot's initial configuration."""

    name: str
    hole_xy_m: tuple[float, float]
    hole_yaw_rad: float = Field(
        0.0, description="hole yaw relative to the peg's yaw at q0 (0: faces aligned) [rad]"
    )
    q0_rad: tuple[float, float, float, float, float, float]


class RandomizationSettings(Section):
    """Amplitudes of the seeded jitter applied on top of a trial (uniform in +-value)."""

    hole_xy_m: float = Field(0.01, ge=0)
    hole_yaw_rad: float = Field(0.02, ge=0)
    start_m: float = Field(0.01, ge=0, description="initial peg position jitter (via IK) [m]")
    camera_pos_m: float = Field(0.01, ge=0)
    camera_rot_rad: float = Field(0.015, ge=0, description="pan/tilt jitter of each camera [rad]")
    light_intensity: float = Field(0.15, ge=0, description="relative intensity jitter")
    light_dir_rad: float = Field(0.15, ge=0)
    # a random start (trial None): the peg point beside or behind the hole
    start_radius_m: tuple[float, float] = Field(
        (0.06, 0.10), description="random start: horizontal distance from the hole [m]"
    )
    start_height_m: tuple[float, float] = Field(
        (0.08, 0.12), description="random start: height above the rim [m]"
    )
    start_angle_rad: tuple[float, float] = Field(
        (-0.15 * math.pi, 1.15 * math.pi),
        description="random start: direction from the hole, about z from +x [rad]",
    )

    @model_validator(mode="after")
    def _ranges_ordered(self) -> RandomizationSettings:
        for name in ("start_radius_m", "start_height_m", "start_angle_rad"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"{name} must be a finite (low, high) pair with low <= high")
        return self


class SuccessSettings(Section):
    depth_m: float = Field(0.030, gt=0, description="required insertion depth after release [m]")
    tilt_max_rad: float = Field(0.0873, gt=0, description="max peg tilt at rest (5 deg) [rad]")
    contact_force_N: float = Field(
        1.0, gt=0, description="peg-fixture contact above this before insertion = collision [N]"
    )
    insertion_start_depth_m: float = Field(
        0.002, ge=0, description="insertion begins when the peg point is this far below the rim"
    )
    settle_s: float = Field(0.5, ge=0, description="physics time simulated after release [s]")
    descent_force_max_N: float = Field(
        10.0,
        gt=0,
        description="a success needs the peak peg-fixture force from the rim crossing to the "
        "release at most this [N] (an insertion, not a push through soft contacts)",
    )


class SceneSettings(Section):
    camera: CameraSettings = CameraSettings()
    baseline_m: float = Field(0.4, gt=0)
    camera_distance_m: float = Field(0.62, gt=0, description="rig centre to look-at point [m]")
    camera_elevation_deg: float = Field(35.0, gt=0, lt=90)
    look_at_m: Vec3 = Field((0.10, -0.32, 0.09), description="where both cameras point [m]")
    lights: list[LightSettings] = Field(
        default_factory=lambda: [
            LightSettings(direction=(0.3, 0.5, -1.0), intensity=0.65, castshadow=True),
            LightSettings(direction=(-0.4, -0.6, -1.0), intensity=0.35),
        ]
    )
    ambient: float = Field(0.25, ge=0, le=1, description="headlight ambient term")
    lighting: LightingSettings = Field(
        LightingSettings(), description="lighting preset (sim.lighting): a name or {preset, seed}"
    )
    shadows: bool = Field(
        False, description="render shadows (3x the render time on CPU; shadow acne on the fixture)"
    )
    render_samples: int = Field(
        4, ge=0, le=16, description="MSAA samples of the offscreen buffer (0: ~2x faster, aliased)"
    )
    physics_hz: float = Field(
        600.0,
        ge=100,
        description="physics rate [Hz] (>= 500 advised); a control tick is "
        "round(physics_hz / control_hz) physics steps, exact for 600 / 30",
    )
    control_hz: float = Field(30.0, gt=0)
    accel_limit_rad_s2: float = Field(3.0, gt=0, description="speedj acceleration limit")
    protective_stop_N: float = Field(
        150.0,
        ge=0,
        description="peg-fixture force that stops the arm (UR e-Series default force limit "
        "150 N); 0 disables",
    )
    fixture_wall_m: float = Field(0.03, gt=0)
    fixture_floor_m: float = Field(0.005, gt=0)
    cylinder_segments: int = Field(
        24,
        ge=8,
        le=128,
        description="wall boxes around a round hole: its corners are r (1 / cos(pi / n) - 1) "
        "outside the bore (24: 0.18 mm at r = 20.5 mm; 72: 0.02 mm)",
    )
    peg_density_kg_m3: float = Field(700.0, gt=0)
    friction: float = Field(0.5, gt=0, description="peg/fixture sliding friction")
    hole_region_m: tuple[float, float] = Field(
        (0.05, 0.04), description="random trials: hole xy within look_at +- this [m]"
    )
    randomization: RandomizationSettings = RandomizationSettings()
    success: SuccessSettings = SuccessSettings()
    trials: list[TrialSettings] = Field(default_factory=list)

    @model_validator(mode="after")
    def _rates(self) -> SceneSettings:
        if self.control_hz > self.physics_hz:
            raise ValueError(
                f"scene.control_hz ({self.control_hz}) must not exceed physics_hz "
                f"({self.physics_hz})"
            )
        return self
