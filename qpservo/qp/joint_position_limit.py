"""Joint position limits as velocity bounds: in one tick, cover at most ``gain`` of the
distance to ``[q_min + margin, q_max - margin]`` (outside it, the bound pulls back in)."""

from __future__ import annotations

import numpy as np

from qpservo.qp.types import Bounds, TickContext


class JointPositionLimit:
    slackable = False
    name = "joint_position"

    def __init__(
        self, q_min: np.ndarray, q_max: np.ndarray, *, margin_rad: float = 0.02, gain: float = 0.5
    ) -> None:
        self.q_min = np.asarray(q_min, float) + margin_rad
        self.q_max = np.asarray(q_max, float) - margin_rad
        if np.any(self.q_min >= self.q_max):
            raise ValueError("joint position limits (with margin) are empty for some joint")
        self.gain = float(gain)
        self._labels = tuple(f"q[{i}]" for i in range(self.q_min.shape[0]))
        self._limits = np.stack([self.q_min, self.q_max])  # (2, n): both bounds in one step
        self._limits.setflags(write=False)

    def rows(self, ctx: TickContext) -> Bounds:
        both = (self.gain / ctx.dt) * (self._limits - ctx.q)
        return Bounds(both[0], both[1], self._labels)
