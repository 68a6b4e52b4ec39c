"""The parts of a :class:`~qpservo.qp.plan.StackPlan`: the inequality rows as one linear
map of the tick's basis, and the variable bounds with their constant parts intersected.

Each compile function reads one known provider's parameters and writes the same numbers its
``rows`` makes (see each provider's module for the maths)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from qpservo.qp.cartesian_speed import NORMALS, CartesianSpeed
from qpservo.qp.field_of_view import FieldOfView
from qpservo.qp.joint_acceleration_limit import JointAccelerationLimit
from qpservo.qp.joint_position_limit import JointPositionLimit
from qpservo.qp.relation_barrier import RelationBarrier
from qpservo.qp.types import Provider
from relations.names import N_COLUMNS, peg_columns


class Inequalities(NamedTuple):
    """``G = L [B; J_p]`` (m, n) and ``h = gamma (b - A_s s)`` (m,) for all inequality rows,
    in the providers' order. ``L`` (m, 2 views + 3), ``A_s`` (m, 8), ``b``, ``gamma`` (m,)."""

    m: int
    L: np.ndarray
    A_s: np.ndarray
    b: np.ndarray
    gamma: np.ndarray
    #: per relation barrier: its rows in ``values``
    value_rows: tuple[tuple[RelationBarrier, slice], ...]


def _peg_picker(sides: tuple[str, ...]) -> np.ndarray:
    """``P`` (2 views, 8) with ``P s`` the views' peg points ``[u, v]`` in ``sides`` order."""
    P = np.zeros((2 * len(sides), N_COLUMNS))
    for i, side in enumerate(sides):
        cols = peg_columns(side)
        P[2 * i, cols.start] = 1.0
        P[2 * i + 1, cols.start + 1] = 1.0
    return P


def _block(p: Provider, sides: tuple[str, ...], image_size: tuple[int, int]):
    """``(L_B (rows, 2 views), L_J (rows, 3), A_s (rows, 8), b (rows,), gamma)`` of one
    inequality provider."""
    c2 = 2 * len(sides)
    if isinstance(p, RelationBarrier):
        A_peg = p.peg_columns(sides)
        return A_peg, np.zeros((A_peg.shape[0], 3)), p.A, p.b, p.gamma
    if isinstance(p, FieldOfView):
        S, c, _ = p.layout(sides, image_size)
        return S, np.zeros((S.shape[0], 3)), S @ _peg_picker(sides), c, p.gamma
    if isinstance(p, CartesianSpeed):
        rows = NORMALS.shape[0]
        h = p.rhs
        return np.zeros((rows, c2)), NORMALS, np.zeros((rows, N_COLUMNS)), h, 1.0
    raise TypeError(f"no plan for provider {p.name} ({type(p).__name__})")


def compile_inequalities(
    providers: list[tuple[Provider, int]],
    *,
    n: int,
    sides: tuple[str, ...],
    image_size: tuple[int, int],
) -> Inequalities:
    """The inequality rows of ``providers`` (each with its row count at a probe context)."""
    c2 = 2 * len(sides)
    Ls, As, bs, gs, value_rows = [], [], [], [], []
    m = 0
    for p, rows in providers:
        L_B, L_J, A_s, b, gamma = _block(p, sides, image_size)
        if L_B.shape[0] != rows:
            raise ValueError(f"provider {p.name}: the plan has {L_B.shape[0]} rows, not {rows}")
        Ls.append(np.concatenate([L_B, L_J], axis=1))
        As.append(A_s)
        bs.append(b)
        gs.append(np.full(rows, gamma))
        if isinstance(p, RelationBarrier):
            value_rows.append((p, slice(m, m + rows)))
        m += rows
    if not m:
        z = np.zeros(0)
        return Inequalities(0, np.zeros((0, c2 + 3)), np.zeros((0, N_COLUMNS)), z, z, ())
    out = (np.concatenate(Ls), np.concatenate(As), np.concatenate(bs), np.concatenate(gs))
    for a in out:
        a.setflags(write=False)
    return Inequalities(m, *out, tuple(value_rows))


class _Position(NamedTuple):
    gain: float
    limits: np.ndarray  # (2, n) [q_min + margin; q_max - margin] [rad]


class _Acceleration(NamedTuple):
    step_per_s: float  # margin * a_max [rad/s^2]
    qd_max: np.ndarray  # (n,) [rad/s]


def joint_position(p: JointPositionLimit) -> _Position:
    limits = np.stack([p.q_min, p.q_max])
    limits.setflags(write=False)
    return _Position(p.gain, limits)


def acceleration(p: JointAccelerationLimit, n: int) -> _Acceleration:
    if p.qd_max.shape != (n,):
        raise ValueError(f"joint acceleration limit for {p.qd_max.shape} joints, got {n}")
    return _Acceleration(p.margin * p.a_max, p.qd_max)


class BoundsPlan(NamedTuple):
    """``lower <= qd <= upper``: the constant bounds (joint speeds) intersected once, the
    joint-position and acceleration bounds each tick."""

    lower: np.ndarray  # (n,) [rad/s]
    upper: np.ndarray  # (n,)
    positions: list[_Position]
    accels: list[_Acceleration]

    def fill(self, lb: np.ndarray, ub: np.ndarray, t) -> None:
        """Write this tick's bounds into ``lb``, ``ub`` (n,) (``t`` a ``TickArrays``)."""
        lo, up = self.lower, self.upper
        for gain, limits in self.positions:
            both = (gain / t.dt) * (limits - t.q)
            lo = np.maximum(lo, both[0], out=lb)
            up = np.minimum(up, both[1], out=ub)
        qd_now = t.qd_now
        if qd_now is not None:
            for step_per_s, qd_max in self.accels:
                if qd_now.shape != qd_max.shape:
                    raise ValueError(
                        f"measured joint velocity has shape {qd_now.shape}, expected {qd_max.shape}"
                    )
                step = step_per_s * t.dt
                centre = np.clip(qd_now, -qd_max, qd_max)
                lo = np.maximum(lo, np.maximum(centre - step, -qd_max), out=lb)
                up = np.minimum(up, np.minimum(centre + step, qd_max), out=ub)
        if lo is not lb:
            lb[:] = lo
            ub[:] = up
