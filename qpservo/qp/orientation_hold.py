"""Hold the peg's orientation: zero angular velocity ``J_w qd = 0`` (paper: linear mode)."""

from __future__ import annotations

import numpy as np

from qpservo.qp.types import Equality, TickContext

_ZERO = np.zeros(3)
_ZERO.setflags(write=False)


class OrientationHold:
    slackable = False
    name = "orientation"

    def rows(self, ctx: TickContext) -> Equality:
        return Equality(ctx.J_w, _ZERO, ("w_x", "w_y", "w_z"))
