"""A compiled :func:`~qpservo.qp.problem.build`: what does not change between ticks made once.

The providers stay the specification: their ``rows(ctx)`` is the one place each constraint's
maths is written, and :func:`~qpservo.qp.problem.build` stacks them. A :class:`StackPlan`
is made from one list of providers (for one set of views, image size and joint count) and
gives the same :class:`~qpservo.qp.problem.QPProblem` (to rounding, ~1e-16 relative) with
fewer steps per tick:

* every inequality row is linear in the tick's basis ``X = [B; J_p]`` (2 views * 2 + 3, n)
  (the relation and field-of-view rows read the image Jacobians ``B``, the speed rows
  ``J_p``), so ``G = L X`` with ``L`` fixed: one product;
* every right-hand side is affine in the relation variables ``s`` (8,):
  ``h = gamma (b - A_s s)`` with ``A_s`` zero for the speed rows (``gamma = 1``);
* the bounds' constant parts (joint speeds) are intersected once; the identity rows, the
  inequalities' lower bounds and the equality layout are copied from templates.

The rows are then made unit-norm by the same helper as ``build``. A provider of a kind the
plan does not know (exact type) gives no plan (:func:`compile_plan` returns None): the
caller builds through the providers. The providers' parameters are read once, at
compilation: a changed provider needs a new plan. Labels come from the providers' own
rows at compilation, so ``describe()`` and the infeasibility reports are unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from qpservo.qp.cartesian_speed import CartesianSpeed
from qpservo.qp.field_of_view import FieldOfView
from qpservo.qp.joint_acceleration_limit import JointAccelerationLimit
from qpservo.qp.joint_position_limit import JointPositionLimit
from qpservo.qp.joint_velocity_limit import JointVelocityLimit
from qpservo.qp.orientation_hold import OrientationHold
from qpservo.qp.plan_blocks import (
    BoundsPlan,
    Inequalities,
    acceleration,
    compile_inequalities,
    joint_position,
)
from qpservo.qp.problem import BIG, NO_LOWER, QPProblem, _to_unit_rows
from qpservo.qp.relation_barrier import RelationBarrier
from qpservo.qp.types import Constraint, Equality, Objective, Provider, TickContext, ViewStack
from qpservo.qp.yaw_rate import YawRate

#: the provider kinds a plan compiles (exact types: a subclass may change ``rows``)
KNOWN_KINDS = (
    RelationBarrier,
    FieldOfView,
    CartesianSpeed,
    JointVelocityLimit,
    JointPositionLimit,
    JointAccelerationLimit,
    OrientationHold,
    YawRate,
)


class TickArrays(NamedTuple):
    """What a plan reads at one tick (the :class:`TickContext` fields the known kinds use)."""

    q: np.ndarray  # (n,) [rad]
    J_p: np.ndarray  # (3, n) [m/rad]
    J_w: np.ndarray  # (3, n)
    dt: float  # [s]
    B: np.ndarray  # (2 * views, n) image Jacobians stacked in view order [px/rad]
    s: np.ndarray  # (8,) the relation variables [px]
    qd_now: np.ndarray | None = None  # (n,) [rad/s]

    @classmethod
    def of(cls, ctx: TickContext) -> TickArrays:
        return cls(ctx.q, ctx.J_p, ctx.J_w, ctx.dt, ctx.peg_jacobian, ctx.s_vector(), ctx.qd_now)


class PlannedProblem(NamedTuple):
    problem: QPProblem
    #: (m,) ``b - A_s s`` per inequality row (a relation block's barrier values [px])
    values: np.ndarray


@dataclass(frozen=True)
class StackPlan:
    """The compiled stacking of one provider list (see the module docstring)."""

    n: int
    sides: tuple[str, ...]
    image_size: tuple[int, int]
    ineq: Inequalities
    bounds: BoundsPlan
    #: per equality block: rows (start, stop) in ``A`` and its constant rhs (None: a hold
    #: that the yaw servo's ``omega`` may replace)
    eq_blocks: tuple[tuple[int, int, np.ndarray | None], ...]
    C0: np.ndarray  # (n + m + k, n) template: identity rows, zeros elsewhere
    lower0: np.ndarray  # (n + m + k,) template: NO_LOWER for the inequalities, b for eqs
    upper0: np.ndarray  # (n + m + k,) template: b for the equalities
    label_parts: tuple[tuple[str, int, tuple[str, ...]], ...]
    eq_label_parts: tuple[tuple[str, int, tuple[str, ...]], ...]
    slack_parts: tuple[bool, ...]
    #: row slice of ``values`` per relation barrier (by identity)
    value_rows: tuple[tuple[RelationBarrier, slice], ...]

    def values_of(self, barrier: RelationBarrier, values: np.ndarray) -> np.ndarray | None:
        """The barrier values ``b - A s`` (its rows, [px]) of ``barrier`` in ``values``."""
        for b, sl in self.value_rows:
            if b is barrier:
                return values[sl]
        return None

    def build(
        self, objective: Objective, t: TickArrays, *, omega: np.ndarray | None = None
    ) -> PlannedProblem:
        """The tick's problem (fresh arrays: a kept problem stays valid). ``omega`` (3,)
        [rad/s]: the right-hand side of every orientation hold this tick (the yaw servo's
        :class:`~qpservo.qp.yaw_rate.YawRate` in place of the hold)."""
        n, ineq = self.n, self.ineq
        m = ineq.m
        nm = n + m
        C = self.C0.copy()
        upper = self.upper0.copy()
        lower = self.lower0.copy()
        G, h, lb, ub = C[n:nm], upper[n:nm], lower[:n], upper[:n]
        A, b = C[nm:], upper[nm:]
        if m:
            np.dot(ineq.L, np.concatenate((t.B, t.J_p)), out=G)
            values = ineq.b - np.dot(ineq.A_s, t.s)
            np.multiply(values, ineq.gamma, out=h)
        else:
            values = np.zeros(0)
        self.bounds.fill(lb, ub, t)
        for start, stop, rhs in self.eq_blocks:
            A[start:stop] = t.J_w
            if rhs is None and omega is not None:
                b[start:stop] = omega
                lower[nm + start : nm + stop] = omega
        scale = _to_unit_rows(G, h)
        problem = QPProblem(
            H=objective.H,
            c=objective.c,
            G=G,
            h=h,
            A=A,
            b=b,
            lb=lb,
            ub=ub,
            row_scale=scale,
            label_parts=self.label_parts,
            eq_label_parts=self.eq_label_parts,
            slack_parts=self.slack_parts,
            C=C,
            upper=upper,
            lower=lower,
        )
        return PlannedProblem(problem, values)


def _probe(n: int, sides: tuple[str, ...], image_size: tuple[int, int]) -> TickContext:
    """A context of the plan's shape (zeros; the rows' labels and shapes are read from it)."""
    c = len(sides)
    z2 = np.zeros((c, 2))
    views = ViewStack(sides, z2, z2.copy(), np.zeros((c, 2, 3)), np.ones(c), np.zeros((2 * c, n)))
    zn = np.zeros((3, n))
    return TickContext(np.zeros(n), zn, zn.copy(), 1.0, views, image_size)


def compile_plan(
    providers: list[Provider],
    *,
    n: int,
    sides: tuple[str, ...],
    image_size: tuple[int, int],
) -> StackPlan | None:
    """The plan of ``providers`` for ``n`` joints, the views ``sides`` and ``image_size``
    (width, height) [px]; None when a provider is of a kind not in :data:`KNOWN_KINDS`
    (build through the providers then). Raises what the providers' ``rows`` raise for a
    context of that shape (e.g. relation rows on a view without a measurement)."""
    if any(type(p) not in KNOWN_KINDS for p in providers):
        return None
    probe = _probe(n, sides, image_size)
    ineq_parts, eq_parts, slack = [], [], []
    ineq: list[tuple[Provider, int]] = []
    eqs: list[tuple[int, int, np.ndarray | None]] = []
    const = BoundsPlan(np.full(n, -BIG), np.full(n, BIG), [], [])
    k = 0
    for p in providers:
        r = p.rows(probe)
        if isinstance(p, JointVelocityLimit):
            lower = np.maximum(const.lower, -p.qd_max)
            const = const._replace(lower=lower, upper=np.minimum(const.upper, p.qd_max))
        elif isinstance(p, JointPositionLimit):
            const.positions.append(joint_position(p))
        elif isinstance(p, JointAccelerationLimit):
            const.accels.append(acceleration(p, n))
        elif isinstance(r, Equality):  # an orientation hold or a yaw rate
            k2 = k + r.b.shape[0]
            eqs.append((k, k2, p.omega if isinstance(p, YawRate) else None))
            eq_parts.append((p.name, k2 - k, r.labels))
            k = k2
        elif isinstance(r, Constraint):  # relation, field of view, speed
            ineq.append((p, r.h.shape[0]))
            ineq_parts.append((p.name, r.h.shape[0], r.labels))
            slack.append(p.slackable)
    block = compile_inequalities(ineq, n=n, sides=sides, image_size=image_size)
    parts = (tuple(ineq_parts), tuple(eq_parts), tuple(slack))
    return _assemble(n, sides, image_size, block, const, eqs, k, parts)


def _assemble(n, sides, image_size, block, bounds, eqs, k, parts) -> StackPlan:
    m = block.m
    C0 = np.zeros((n + m + k, n))
    C0[:n] = np.eye(n)
    lower0 = np.zeros(n + m + k)
    lower0[n : n + m] = NO_LOWER
    upper0 = np.zeros(n + m + k)
    for start, stop, b in eqs:
        if b is not None:
            lower0[n + m + start : n + m + stop] = b
            upper0[n + m + start : n + m + stop] = b
    for a in (C0, lower0, upper0):
        a.setflags(write=False)
    return StackPlan(
        n,
        sides,
        tuple(image_size),
        block,
        bounds,
        tuple(eqs),
        C0,
        lower0,
        upper0,
        parts[0],
        parts[1],
        parts[2],
        block.value_rows,
    )
