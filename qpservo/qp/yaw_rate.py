"""Hold the peg's orientation but for a commanded rate about one axis: ``J_w qd = w_axis a``.

The yaw servo's row (``qpservo.perception.yaw`` measures the yaw, ``laws.yaw_rate`` makes
the rate): the two rotations across ``a`` stay held as in :class:`OrientationHold`, the
rotation about ``a`` (the hole's axis, unit, base frame) turns at ``rate_rad_s``. Only the
robot's kinematics enter (``J_w`` is world-aligned); no camera parameter does."""

from __future__ import annotations

import numpy as np

from qpservo.qp.types import Equality, TickContext


class YawRate:
    slackable = False
    name = "orientation"

    def __init__(self, axis: np.ndarray, rate_rad_s: float) -> None:
        a = np.asarray(axis, float)
        n = float(np.linalg.norm(a))
        if a.shape != (3,) or not n > 0:
            raise ValueError(f"yaw axis must be a non-zero 3-vector, got {axis!r}")
        self.omega = (float(rate_rad_s) / n) * a  # (3,) [rad/s]

    def rows(self, ctx: TickContext) -> Equality:
        return Equality(ctx.J_w, self.omega, ("w_x", "w_y", "w_z"))
