"""The refuelling port's geometry: the top face region O the eye-in-hand servo uses.

The port is a brushed-steel ring (``ring_outer_radius_m``, ``ring_inner_radius_m``)
around a dark opening; the keyed variant adds the flap's hinge block beside the ring
(at +x of the port frame), which gives the region an orientation. The port frame has
its z axis along the port's axis (out of the car-body panel), origin at the ring's
top-face centre. Shared by the kinematic simulation and the MuJoCo world, so both see
the same region.
"""

from __future__ import annotations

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
