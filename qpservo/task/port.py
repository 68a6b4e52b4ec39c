"""The refuelling port's geometry: the top face region O the eye-in-hand servo uses.

The port is a brushed-steel ring (``ring_outer_radius_m``, ``ring_inner_radius_m``)
around a dark opening; the keyed variant adds the flap's hinge block beside the ring
(at +x of the port frame), which gives the region an orientation. The port frame has
its z axis along the port's axis (out of the car-body panel), origin at the ring's
top-face centre. Shared by the kinematic simulation and the MuJoCo world, so both see
the same region.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field, model_validator

from qpservo.settings.base import Section


class PortSpec(Section):
    ring_outer_radius_m: float = Field(0.020, gt=0)
    ring_inner_radius_m: float = Field(0.013, gt=0)
    keyed: bool = Field(True, description="with the flap's hinge block (yaw observable)")
    hinge_inner_m: float = Field(0.022, gt=0, description="hinge block's near edge from the axis")
    hinge_outer_m: float = Field(0.030, gt=0, description="hinge block's far edge from the axis")
    hinge_half_width_m: float = Field(0.005, gt=0)

    @model_validator(mode="after")
    def _nested(self) -> PortSpec:
        if not self.ring_inner_radius_m < self.ring_outer_radius_m:
            raise ValueError("ring_inner_radius_m must be smaller than ring_outer_radius_m")
        if not self.ring_outer_radius_m < self.hinge_inner_m < self.hinge_outer_m:
            raise ValueError(
                "the hinge block must lie outside the ring: "
                "ring_outer_radius_m < hinge_inner_m < hinge_outer_m"
            )
        return self

    def region_contours(self, n: int = 256) -> list[np.ndarray]:
        """The top-face region O in the port frame's (x, y) plane [m]: outer circle, inner
        circle (a hole) and, keyed, the hinge block (each (k, 2), counter-clockwise)."""
        a = 2 * np.pi * np.arange(n) / n
        ring = np.c_[np.cos(a), np.sin(a)]
        out = [self.ring_outer_radius_m * ring, self.ring_inner_radius_m * ring]
        if self.keyed:
            x0, x1, w = self.hinge_inner_m, self.hinge_outer_m, self.hinge_half_width_m
            out.append(np.array([[x0, -w], [x1, -w], [x1, w], [x0, w]]))
        return out


# ---------------------------------------------------------------- poses in the port frame
def _rotation(axis, angle_rad: float) -> np.ndarray:
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle_rad) * K + (1 - math.cos(angle_rad)) * K @ K


def desired_pose(z_star: float) -> np.ndarray:
    """Camera pose (4, 4) in the port frame: ``z_star`` [m] above the port centre, optical
    axis down the port axis, camera x along the port's x (OpenCV camera axes)."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = z_star
    return T


def start_pose(
    seed: int,
    *,
    z_star: float = 0.15,
    lateral_m: float = 0.03,
    depth_m: float = 0.05,
    yaw_deg: float = 20.0,
    tilt_deg: float = 10.0,
) -> np.ndarray:
    """A seeded start pose (4, 4) in the port frame: :func:`desired_pose` moved by
    (dx, dy) in +-``lateral_m``, dz in +-``depth_m``, turned by +-``yaw_deg`` about the
    optical axis, then tilted by +-``tilt_deg`` about a random horizontal axis through
    the port centre (an orbit: the port stays in view, as after a coarse positioning)."""
    rng = np.random.default_rng(seed)
    dx, dy = rng.uniform(-lateral_m, lateral_m, 2)
    dz = rng.uniform(-depth_m, depth_m)
    yaw = math.radians(rng.uniform(-yaw_deg, yaw_deg))
    tilt = math.radians(rng.uniform(-tilt_deg, tilt_deg))
    phi = rng.uniform(0, 2 * math.pi)
    T = desired_pose(z_star)
    T[:3, 3] += [dx, dy, dz]
    T[:3, :3] = T[:3, :3] @ _rotation((0, 0, 1), yaw)
    orbit = np.eye(4)
    orbit[:3, :3] = _rotation((math.cos(phi), math.sin(phi), 0.0), tilt)
    return orbit @ T


def pose_error(T: np.ndarray, T_des: np.ndarray) -> dict[str, float]:
    """Camera pose error against the desired pose (both (4, 4) in one frame whose z is
    the port axis): lateral (across the port axis) [mm], depth (along it) [mm], yaw about
    the optical axis [deg], tilt of the optical axis [deg]."""
    d = T[:3, 3] - T_des[:3, 3]
    Rr = T_des[:3, :3].T @ T[:3, :3]
    return {
        "lateral_mm": 1e3 * math.hypot(d[0], d[1]),
        "depth_mm": 1e3 * abs(float(d[2])),
        "yaw_deg": math.degrees(abs(math.atan2(Rr[1, 0], Rr[0, 0]))),
        "tilt_deg": math.degrees(math.acos(float(np.clip(Rr[2, 2], -1.0, 1.0)))),
    }
