"""Cartesian speed bound of the peg point, linearised: ``n_k^T J_p qd <= h`` for the 26
face normals of a polytope (6 axis, 12 edge-diagonal and 8 corner-diagonal directions)
scaled so that its *circumscribed* radius is ``v_max``: every velocity the rows allow has
``||J_p qd|| <= v_max`` (the realised speed is bounded, not only the speed along the
normals); the inscribed radius, the slowest full-speed direction, is ~0.87 ``v_max``.
"""

from __future__ import annotations

import itertools

import numpy as np

from qpservo.qp.types import Constraint, TickContext


def _normals() -> np.ndarray:
    """The 26 unit directions of a 3x3x3 grid around the origin, shape (26, 3)."""
    grid = [np.array(d, float) for d in itertools.product((-1, 0, 1), repeat=3) if any(d)]
    return np.array([d / np.linalg.norm(d) for d in grid])


def circumradius(normals: np.ndarray) -> float:
    """Largest ``||v||`` over the vertices of ``{v : N v <= 1}`` (every triple of planes
    whose intersection satisfies all rows), shape of ``normals`` (m, 3)."""
    best = 0.0
    for i, j, k in itertools.combinations(range(normals.shape[0]), 3):
        A = normals[[i, j, k]]
        if abs(np.linalg.det(A)) < 1e-9:
            continue
        v = np.linalg.solve(A, np.ones(3))
        if np.all(normals @ v <= 1.0 + 1e-9):
            best = max(best, float(np.linalg.norm(v)))
    return best


NORMALS = _normals()  # (26, 3) the rows' unit normals
_R = circumradius(NORMALS)  # ~1.15 for the 26 directions
_LABELS = tuple(f"speed[{i}]" for i in range(NORMALS.shape[0]))


class CartesianSpeed:
    slackable = False
    name = "speed"

    def __init__(self, max_speed_m_s: float) -> None:
        if max_speed_m_s <= 0:
            raise ValueError("max_speed_m_s must be positive")
        self.v_max = float(max_speed_m_s)
        #: (26,) the rows' right-hand side [m/s] (read-only)
        self.rhs = np.full(NORMALS.shape[0], self.v_max / _R)
        self.rhs.setflags(write=False)

    def rows(self, ctx: TickContext) -> Constraint:
        return Constraint(NORMALS @ ctx.J_p, self.rhs, _LABELS)
