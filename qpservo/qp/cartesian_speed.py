"""Cartesian speed bound of the peg point, linearised: ``n_k^T J_p qd <= v_max`` for the
14 face normals of a polytope containing the ball of radius ``v_max`` (6 axis and 8
diagonal directions; the largest allowed speed is at most ~1.27 ``v_max``)."""

from __future__ import annotations

import itertools

import numpy as np

from qpservo.qp.types import Constraint, TickContext


def _normals() -> np.ndarray:
    axes = np.vstack([np.eye(3), -np.eye(3)])
    diag = np.array(list(itertools.product((-1.0, 1.0), repeat=3))) / np.sqrt(3.0)
    return np.vstack([axes, diag])


_N = _normals()
_LABELS = tuple(f"speed[{i}]" for i in range(_N.shape[0]))


class CartesianSpeed:
    slackable = False
    name = "speed"

    def __init__(self, max_speed_m_s: float) -> None:
        if max_speed_m_s <= 0:
            raise ValueError("max_speed_m_s must be positive")
        self.v_max = float(max_speed_m_s)
        self._h = np.full(_N.shape[0], self.v_max)
        self._h.setflags(write=False)

    def rows(self, ctx: TickContext) -> Constraint:
        return Constraint(_N @ ctx.J_p, self._h, _LABELS)
