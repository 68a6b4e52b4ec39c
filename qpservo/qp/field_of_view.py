"""Field-of-view barrier rows: keep the tracked peg point ``margin`` px inside each image.

Per view, four rows ``-u, +u, -v, +v`` as control-barrier conditions:
``S B qd <= gamma (c - S y)`` with ``B`` the view's image Jacobian (2, n) and
``c = [-m, W - m, -m, H - m]``. The rows are hard (not slackable): an infeasible tick gives
way on the relations, never on keeping the peg in view.
"""

from __future__ import annotations

import numpy as np

from qpservo.qp.types import Constraint, TickContext

_S = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
_KINDS = ("u_min", "u_max", "v_min", "v_max")


class FieldOfView:
    slackable = False  # hard: the least-violating QP never trades the view for a relation
    name = "fov"

    def __init__(self, *, margin_px: float, gamma: float) -> None:
        self.margin = float(margin_px)
        self.gamma = float(gamma)
        # per (views, image size): the block-diagonal selector S, the bounds c, the labels
        self._layout: dict[tuple, tuple[np.ndarray, np.ndarray, tuple[str, ...]]] = {}

    def layout(self, sides: tuple[str, ...], size: tuple[int, int]):
        """``(S (4 views, 2 views), c (4 views,), labels)`` for ``sides`` and ``size``
        (width, height) [px]: the rows are ``S B qd <= gamma (c - S y)``."""
        key = (sides, size)
        if key not in self._layout:
            S = np.kron(np.eye(len(sides)), _S)
            m, (W, H) = self.margin, size
            c = np.tile([-m, W - m, -m, H - m], len(sides))
            labels = tuple(f"fov/{s}/{k}" for s in sides for k in _KINDS)
            self._layout[key] = (S, c, labels)
        return self._layout[key]

    def rows(self, ctx: TickContext) -> Constraint | None:
        if not ctx.views.sides:
            return None
        layout = self._layout.get((ctx.views.sides, ctx.image_size))
        S, c, labels = layout or self.layout(ctx.views.sides, ctx.image_size)
        G = S @ ctx.peg_jacobian
        h = self.gamma * (c - S @ ctx.peg_points)
        return Constraint(G, h, labels)
