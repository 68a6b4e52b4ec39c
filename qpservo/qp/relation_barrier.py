"""Control-barrier rows for compiled image-space relations ``A s <= b``.

``s`` is the relations' 8-vector ``[u_peg_l, v_peg_l, u_hole_l, v_hole_l, u_peg_r, ...]``.
With ``h = b - A s`` and a static hole, ``dh/dt = -sum_c a_peg,c^T dy_c/dt`` and
``dy_c/dt = D_c(y_c) J_p qd / z_c``. The barrier condition ``dh/dt >= -gamma h`` becomes
``sum_c a_peg,c^T D_hat_c J_p qd / z_hat_c <= gamma h`` (px/s), one row per relation row;
a row that mixes views sums its views' contributions.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from qpservo.qp.types import Constraint, TickContext
from relations.names import COLUMNS, N_COLUMNS, VIEWS, peg_columns


def as_inequalities(compiled: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(A (m, 8), b (m,))`` from a ``relations.Compiled`` (or any object with ``A``/``b``,
    or an ``(A, b)`` pair). Checks the shapes and, when present, the column order."""
    if isinstance(compiled, tuple):
        A, b = compiled
    else:
        A, b = compiled.A, compiled.b
        cols = getattr(compiled, "columns", None)
        if cols is not None and tuple(cols) != COLUMNS:
            raise ValueError(f"compiled relations have columns {tuple(cols)}, expected {COLUMNS}")
    A = np.atleast_2d(np.asarray(A, dtype=float)).reshape(-1, N_COLUMNS)
    b = np.asarray(b, dtype=float).reshape(-1)
    if A.shape[0] != b.shape[0]:
        raise ValueError(f"relation rows: A has {A.shape[0]} rows but b has {b.shape[0]}")
    return A, b


class RelationBarrier:
    """One CBF row per compiled inequality row (all views at once)."""

    slackable = True

    def __init__(
        self,
        A: np.ndarray,
        b: np.ndarray,
        *,
        gamma: float,
        name: str = "relation",
        labels: tuple[str, ...] | None = None,
    ) -> None:
        self.A, self.b = as_inequalities((A, b))
        self.gamma = float(gamma)
        self.name = name
        # the peg's columns per view; the views a row set uses must be measured
        self._peg: dict[str, np.ndarray] = {v: self.A[:, peg_columns(v)].copy() for v in VIEWS}
        self._used = tuple(v for v in VIEWS if np.any(self._peg[v]))
        self._stacked: dict[tuple[str, ...], np.ndarray] = {}
        # the last context's values: the tick's record reads what its rows computed
        self._last: tuple[TickContext, np.ndarray] | None = None
        self.labels = labels or tuple(f"{name}[{i}]" for i in range(self.A.shape[0]))

    def peg_columns(self, sides: tuple[str, ...]) -> np.ndarray:
        """The peg columns in the order of ``sides`` (m, 2 * views), kept per ``sides``;
        the views the rows use must be measured."""
        A_peg = self._stacked.get(sides)
        if A_peg is not None:
            return A_peg
        for side in self._used:
            if side not in sides:
                raise ValueError(f"relation rows use the {side} view, which has no measurement")
        A_peg = self._stacked[sides] = np.concatenate([self._peg[v] for v in sides], axis=1)
        return A_peg

    @classmethod
    def from_compiled(
        cls, compiled: Any, *, gamma: float, name: str = "relation"
    ) -> RelationBarrier:
        A, b = as_inequalities(compiled)
        return cls(A, b, gamma=gamma, name=name)

    def values(self, ctx: TickContext) -> np.ndarray:
        """Barrier values ``h = b - A s`` (m,) [px]; negative means violated. Computed from
        ``ctx`` (kept for that same context only, so the record reuses the rows' values)."""
        last = self._last
        if last is not None and last[0] is ctx:
            return last[1]
        h = self.b - self.A @ ctx.views.s_vector()
        h.setflags(write=False)
        self._last = (ctx, h)
        return h

    def rows(self, ctx: TickContext) -> Constraint | None:
        if self.A.shape[0] == 0:
            return None
        A_peg = self._stacked.get(ctx.views.sides)
        if A_peg is None:
            A_peg = self.peg_columns(ctx.views.sides)
        G = A_peg @ ctx.peg_jacobian
        return Constraint(G, self.gamma * self.values(ctx), self.labels)
