"""Typed pieces of the per-tick QP over the joint velocity ``qd`` (n,).

A provider returns one of :class:`Constraint` (``G qd <= h``), :class:`Equality`
(``A qd = b``), :class:`Bounds` (``lower <= qd <= upper``) or ``None`` when inactive; the
objective is an :class:`Objective` (``1/2 qd^T H qd + c^T qd``). The QP module only stacks.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np

from relations.names import N_COLUMNS, QUANTITIES, VIEWS, view_columns

#: the column order is view-major with the peg's then the hole's (u, v) in each view
VIEW_MAJOR = QUANTITIES == ("u_peg", "v_peg", "u_hole", "v_hole") and all(
    view_columns(v) == slice(4 * i, 4 * i + 4) for i, v in enumerate(VIEWS)
)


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


class ViewStack(Mapping[str, View]):
    """This tick's views stacked on the first axis (``c`` views, in ``sides`` order); a
    read-only mapping ``{side: View}`` whose :class:`View` objects are made when asked for.

    ``y_peg``, ``y_hole`` (c, 2) [px]; ``D`` (c, 2, 3); ``depth`` (c,) [m]; ``B`` (2c, n)
    [px/rad] (view ``i``'s image Jacobian is ``B[2i:2i+2]``); ``s`` the relation variables
    (8,) and ``D_over_z`` (c, 2, 3) when the caller has them already (else made when first
    asked for). The arrays are not copied."""

    __slots__ = ("sides", "y_peg", "y_hole", "D", "depth", "B", "_s", "_Dz")

    def __init__(self, sides, y_peg, y_hole, D, depth, B, *, s=None, D_over_z=None) -> None:
        self.sides: tuple[str, ...] = sides
        self.y_peg: np.ndarray = y_peg
        self.y_hole: np.ndarray = y_hole
        self.D: np.ndarray = D
        self.depth: np.ndarray = depth
        self.B: np.ndarray = B
        if s is not None:
            s.setflags(write=False)
        self._s: np.ndarray | None = s
        self._Dz: np.ndarray | None = D_over_z

    @classmethod
    def of(cls, views: Mapping[str, View], n: int) -> ViewStack:
        """Stack per-view :class:`View` objects (``n`` joints)."""
        if isinstance(views, ViewStack):
            return views
        vs = list(views.values())
        if not vs:
            z2, z = np.zeros((0, 2)), np.zeros(0)
            return cls((), z2, z2, np.zeros((0, 2, 3)), z, np.zeros((0, n)))
        return cls(
            tuple(views),
            np.array([np.asarray(v.y_peg, float)[:2] for v in vs]),
            np.array([np.asarray(v.y_hole, float)[:2] for v in vs]),
            np.array([v.D for v in vs], dtype=float),
            np.array([v.depth for v in vs], dtype=float),
            np.concatenate([v.B for v in vs]).astype(float, copy=False),
        )

    @property
    def D_over_z(self) -> np.ndarray:
        """``D / depth`` (c, 2, 3) [px/m] (given by the caller or made when asked for)."""
        if self._Dz is None:
            self._Dz = self.D / self.depth[:, None, None]
        return self._Dz

    def __getitem__(self, side: str) -> View:
        i = self.sides.index(side) if side in self.sides else -1
        if i < 0:
            raise KeyError(side)
        return View(
            self.y_peg[i],
            self.y_hole[i],
            self.D[i],
            float(self.depth[i]),
            self.B[2 * i : 2 * i + 2],
        )

    def __contains__(self, side: object) -> bool:
        return side in self.sides

    def __iter__(self) -> Iterator[str]:
        return iter(self.sides)

    def __len__(self) -> int:
        return len(self.sides)

    def s_vector(self) -> np.ndarray:
        """The compiled relations' variables (8,) in ``relations`` column order (a view
        without a measurement contributes zeros); made once, read-only."""
        s = self._s
        if s is None:
            if self.sides == VIEWS and VIEW_MAJOR:  # [peg u v, hole u v] per view, in order
                s = np.concatenate((self.y_peg, self.y_hole), axis=1).reshape(N_COLUMNS)
            else:
                s = np.zeros(N_COLUMNS)
                for i, view in enumerate(self.sides):
                    cols = view_columns(view)
                    s[cols] = (*self.y_peg[i], *self.y_hole[i])
            s.setflags(write=False)
            self._s = s
        return s


@dataclass(frozen=True)
class TickContext:
    """Everything a provider may read at one tick; computed from the tick's inputs
    (never cached on ``q``: the rows depend on the image measurements too).

    ``views`` may be given as ``{side: View}``; it is kept as a :class:`ViewStack`.
    Derived (plain attributes, made once): ``n`` joints, ``peg_jacobian`` the views' image
    Jacobians stacked in view order (2 * views, n) [px/rad], ``peg_points`` the views'
    measured peg points stacked in view order (2 * views,) [px]."""

    q: np.ndarray  # (n,) [rad]
    J_p: np.ndarray  # (3, n) point Jacobian [m/rad]
    J_w: np.ndarray  # (3, n) angular Jacobian (world-aligned) [1/s per rad/s]
    dt: float  # control period [s]
    views: ViewStack = field(default_factory=dict)  # type: ignore[assignment]
    image_size: tuple[int, int] = (640, 480)
    qd_now: np.ndarray | None = None  # (n,) the robot's velocity reference now [rad/s]
    n: int = field(init=False, repr=False, compare=False)
    peg_jacobian: np.ndarray = field(init=False, repr=False, compare=False)
    peg_points: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = self.q.shape[0]
        views = self.views
        if type(views) is not ViewStack:
            views = ViewStack.of(views, n)
        # set once here (the dataclass is frozen), read as plain attributes by providers
        self.__dict__.update(
            views=views, n=n, peg_jacobian=views.B, peg_points=views.y_peg.reshape(-1)
        )

    def s_vector(self) -> np.ndarray:
        """The compiled relations' variables (8,) in ``relations`` column order:
        ``u_peg_l v_peg_l u_hole_l v_hole_l u_peg_r v_peg_r u_hole_r v_hole_r`` (a view
        without a measurement contributes zeros). Computed once per context."""
        return self.views.s_vector()


class Provider(Protocol):
    """A constraint kind: one small class, one method."""

    name: str
    #: rows of this kind may get a slack in the least-violating fallback QP
    slackable: bool

    def rows(self, ctx: TickContext) -> Constraint | Equality | Bounds | None: ...
