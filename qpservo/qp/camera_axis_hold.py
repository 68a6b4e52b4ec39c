"""Hold chosen components of the camera twist at zero (camera frame): e.g. ``w_z`` when the
region has no orientation, or ``w_x, w_y`` in the paper's 4-DOF mode."""

from __future__ import annotations

import numpy as np

from qpservo.qp.camera_context import CameraTickContext
from qpservo.qp.types import Equality, TickContext

TWIST_NAMES = ("v_x", "v_y", "v_z", "w_x", "w_y", "w_z")


class CameraAxisHold:
    slackable = False
    name = "camera_hold"

    def __init__(self, axes: tuple[str, ...]) -> None:
        bad = [a for a in axes if a not in TWIST_NAMES]
        if bad:
            raise ValueError(f"unknown twist components {bad}; use {TWIST_NAMES}")
        self.axes = tuple(axes)
        self._idx = [TWIST_NAMES.index(a) for a in self.axes]

    def rows(self, ctx: TickContext) -> Equality | None:
        if not self.axes or not isinstance(ctx, CameraTickContext):
            return None
        A = ctx.J_cam[self._idx]
        return Equality(A, np.zeros(len(self._idx)), tuple(f"hold/{a}" for a in self.axes))
