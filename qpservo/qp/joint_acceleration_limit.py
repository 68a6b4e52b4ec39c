"""Joint acceleration limit with one tick of latency: the command the robot gets now is
reached within the tick, ``|qd - qd_now| <= a_max dt`` per joint.

The robot tracks a velocity command like UR's ``speedj``: the leading axis accelerates at
``a_max`` and the other joints are scaled with it, so the realised velocity moves along
the straight segment from ``qd_now`` (the velocity reference it holds now, shape (n,)
[rad/s]: the last command, or the measured velocity after a stop) to the command. With
every joint's change within ``a_max dt`` the command is reached before the next tick, and
every velocity realised on the way lies on that segment: the speed rows (a convex set)
that hold at both ends hold all along it. Without this row a large change of command
takes several ticks, during which the robot moves at velocities the QP never checked.

The bounds are kept inside the joint speed limits (a measured speed at a limit gives the
limit, never an empty box); ``margin`` (< 1) leaves room for a measured ``qd_now``'s
error. Inactive when the tick has no ``qd_now``.
"""

from __future__ import annotations

import numpy as np

from qpservo.qp.types import Bounds, TickContext


class JointAccelerationLimit:
    slackable = False
    name = "joint_acceleration"

    def __init__(self, a_max_rad_s2: float, qd_max: np.ndarray, *, margin: float = 0.9) -> None:
        a = float(a_max_rad_s2)
        if not (np.isfinite(a) and a > 0):
            raise ValueError(f"joint acceleration limit must be positive and finite, got {a}")
        if not 0 < margin <= 1:
            raise ValueError(f"margin must be in (0, 1], got {margin}")
        self.a_max = a
        self.margin = float(margin)
        self.qd_max = np.asarray(qd_max, dtype=float)
        self._labels = tuple(f"qdd[{i}]" for i in range(self.qd_max.shape[0]))

    def rows(self, ctx: TickContext) -> Bounds | None:
        qd_now = ctx.qd_now
        if qd_now is None:
            return None
        if qd_now.shape != self.qd_max.shape:
            raise ValueError(
                f"measured joint velocity has shape {qd_now.shape}, expected {self.qd_max.shape}"
            )
        step = self.margin * self.a_max * ctx.dt
        centre = np.clip(qd_now, -self.qd_max, self.qd_max)
        lower = np.maximum(centre - step, -self.qd_max)
        upper = np.minimum(centre + step, self.qd_max)
        return Bounds(lower, upper, self._labels)
