"""Typed pieces of the per-tick QP over the joint velocity ``qd`` (n,).

A provider returns one of :class:`Constraint` (``G qd <= h``), :class:`Equality`
(``A qd = b``), :class:`Bounds` (``lower <= qd <= upper``) or ``None`` when inactive; the
objective is an :class:`Objective` (``1/2 qd^T H qd + c^T qd``). The QP module only stacks.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple, Protocol

import numpy as np

from relations.names import N_COLUMNS, view_columns


class Objective(NamedTuple):
    H: np.ndarray  # (n, n) positive definite
    c: np.ndarray  # (n,)


class Constraint(NamedTuple):
    G: np.ndarray  # (m, n)
    h: np.ndarray  # (m,)
    labels: tuple[str, ...] = ()


class Equality(NamedTuple):
    A: np.ndarray  # (k, n)
    b: np.ndarray  # (k,)
    labels: tuple[str, ...] = ()


class Bounds(NamedTuple):
    lower: np.ndarray  # (n,)
    upper: np.ndarray  # (n,)
    labels: tuple[str, ...] = ()


@dataclass(frozen=True)
class View:
    """One camera's data at this tick (estimated model, measured points)."""

    y_peg: np.ndarray  # (2,) measured peg point [px]
    y_hole: np.ndarray  # (2,) measured (static) hole point [px]
    D: np.ndarray  # (2, 3) estimated depth-independent interaction D_hat(y_peg)
    depth: float  # estimated depth z_hat [m]
    B: np.ndarray  # (2, n) estimated image Jacobian D_hat J_p / z_hat [px/rad]


@dataclass(frozen=True)
class TickContext:
    """Everything a provider may read at one tick; computed from the tick's inputs
    (never cached on ``q``: the rows depend on the image measurements too)."""

    q: np.ndarray  # (n,) [rad]
    J_p: np.ndarray  # (3, n) point Jacobian [m/rad]
    J_w: np.ndarray  # (3, n) angular Jacobian (world-aligned) [1/s per rad/s]
    dt: float  # control period [s]
    views: dict[str, View] = field(default_factory=dict)
    image_size: tuple[int, int] = (640, 480)

    @property
    def n(self) -> int:
        return int(self.q.shape[0])

    def s_vector(self) -> np.ndarray:
        """The compiled relations' variables (8,) in ``relations`` column order:
        ``u_peg_l v_peg_l u_hole_l v_hole_l u_peg_r v_peg_r u_hole_r v_hole_r`` (a view
        without a measurement contributes zeros). Computed once per context."""
        return self._s

    @cached_property
    def peg_jacobian(self) -> np.ndarray:
        """The views' image Jacobians stacked in view order, (2 * views, n) [px/rad]."""
        return np.concatenate([v.B for v in self.views.values()])

    @cached_property
    def peg_points(self) -> np.ndarray:
        """The views' measured peg points stacked in view order, (2 * views,) [px]."""
        return np.concatenate([v.y_peg for v in self.views.values()])

    @cached_property
    def _s(self) -> np.ndarray:
        s = np.zeros(N_COLUMNS)
        for view, v in self.views.items():
            cols = view_columns(view)  # type: ignore[arg-type]
            s[cols] = (*v.y_peg[:2], *v.y_hole[:2])
        s.setflags(write=False)
        return s


class Provider(Protocol):
    """A constraint kind: one small class, one method."""

    name: str
    #: rows of this kind may get a slack in the least-violating fallback QP
    slackable: bool

    def rows(self, ctx: TickContext) -> Constraint | Equality | Bounds | None: ...
