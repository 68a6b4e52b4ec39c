"""The tick context of an eye-in-hand servo: the camera's Jacobian and the region's image.

:class:`CameraTickContext` extends :class:`TickContext` (so the joint and speed providers
read it unchanged: ``J_p``/``J_w`` are the camera origin's world-frame Jacobians) with
the camera-frame twist Jacobian and what the region-in-image rows need.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from qpservo.qp.types import TickContext


@dataclass(frozen=True)
class CameraTickContext(TickContext):
    #: (6, n) camera twist (v [m/s], w [rad/s]) in the camera frame = J_cam qd
    J_cam: np.ndarray = field(default_factory=lambda: np.zeros((6, 0)))
    #: (k, 2) normalised image points of the region kept in view (e.g. its extreme points)
    region_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    #: (k,) their depths [m]
    region_depths: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: (3, 3) camera intrinsics [px]
    K: np.ndarray = field(default_factory=lambda: np.eye(3))
