"""Solve a built :class:`~qpservo.qp.problem.QPProblem`, never hiding infeasibility.

A tick that is infeasible is never hidden: the hard problem fails, the least-violating
problem (a slack ``s >= 0`` on every *slackable* row, penalised by ``rho ||s||^2``) tells
which rows cannot hold and by how much, and ``on_infeasible`` decides the command. The
least-violating command keeps the hard rows (speed, joint limits, holds) by construction:
a solution that misses one beyond ``accuracy`` (an inaccurate solver) is scaled toward
zero until it holds them, or the tick fails (zero) when zero does not hold them either.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np

from qpservo.errors import QPServoError
from qpservo.qp.problem import BIG, QPProblem

Status = Literal["optimal", "infeasible", "failed"]
_NO_ROWS = np.zeros(0, dtype=np.intp)
_NO_ROWS.setflags(write=False)


@dataclass(frozen=True)
class QPResult:
    x: np.ndarray  # (n,) the command (zeros when stopped)
    status: Status
    solve_time_s: float
    solver_status: str
    max_violation: float  # of the hard problem at x, units of qd
    slack: np.ndarray  # (m,) least-violating slack (zeros when feasible)
    violated: tuple[str, ...]  # rows the command violates (infeasible ticks)
    problem: QPProblem | None = None
    #: (m,) ``G x - h`` at ``x`` (optimal ticks; the active rows are read from it)
    residual: np.ndarray | None = None
    active_tol: float = 1e-7

    @cached_property
    def active_rows(self) -> np.ndarray:
        """Indices into ``G`` of the rows holding with equality (within ``active_tol``)."""
        if self.residual is None:
            return _NO_ROWS
        return (self.residual > -self.active_tol).nonzero()[0]

    @property
    def active(self) -> tuple[str, ...]:
        """Labels of the rows holding with equality (within the tolerance)."""
        if self.problem is None or not self.active_rows.size:
            return ()
        labels = self.problem.labels
        return tuple(labels[i] for i in self.active_rows)


class InfeasibleTick(QPServoError, RuntimeError):
    """Raised by callers that want an exception; carries the problem and the result."""

    def __init__(self, problem: QPProblem, result: QPResult) -> None:
        self.problem = problem
        self.result = result
        super().__init__(
            f"infeasible QP tick ({result.solver_status}); "
            f"violated rows: {', '.join(result.violated)}"
            "; widen the relation, lower barrier_gamma, or check the image measurements"
        )


def _hard_violation(P: QPProblem, x: np.ndarray, r: np.ndarray) -> float:
    """Largest violation (>= 0) of the hard rows at ``x``, given ``r = G x - h``."""
    v = max(r.max() if r.size else 0.0, (P.lb - x).max(), (x - P.ub).max(), 0.0)
    if P.A.shape[0]:
        v = max(v, np.abs(P.A @ x - P.b).max())
    return float(v)


def _residual(P: QPProblem, x: np.ndarray) -> tuple[np.ndarray, float]:
    """``r = G x - h`` (m,) and the largest violation (>= 0) of the hard rows at ``x``
    (inequalities, bounds, equalities), from the stacked rows when the problem has them."""
    if P.C is None or P.upper is None or P.lower is None:
        r = P.G @ x - P.h
        return r, _hard_violation(P, x, r)
    Cx = np.dot(P.C, x)  # (np.dot: less call overhead than @ on tiny arrays)
    over = Cx - P.upper
    v = float(np.maximum.reduce(np.maximum(over, P.lower - Cx)))
    n = x.shape[0]
    return over[n : n + P.h.shape[0]], max(v, 0.0)


def solve(
    problem: QPProblem,
    solver,
    *,
    on_infeasible: Literal["stop", "least_violating", "raise"] = "least_violating",
    slack_weight: float = 1e6,
    active_tol: float = 1e-7,
    accuracy: float = 1e-6,
) -> QPResult:
    """Solve the hard QP; on failure solve the least-violating one and act per
    ``on_infeasible``. A solution with a hard-row violation above ``accuracy`` counts as
    a failure of the hard problem (never returned as optimal)."""
    P = problem
    t0 = time.perf_counter()
    stacked = getattr(solver, "solve_stacked", None)  # the stacked form when both have it
    if stacked is not None and P.C is not None:
        x, sstat = stacked(P.H, P.c, P.C[P.n :], P.upper, P.lower, n_eq=P.A.shape[0])
    else:
        x, sstat = solver.solve(P.H, P.c, P.G, P.h, P.A, P.b, P.lb, P.ub)
    if x is not None:
        r, v = _residual(P, x)
        if v <= accuracy:
            dt = time.perf_counter() - t0
            m = r.shape[0]
            return QPResult(x, "optimal", dt, sstat, v, np.zeros(m), (), P, r, active_tol)
        sstat = f"{sstat} (violation {v:.2e} > {accuracy:g})"
    return _least_violating(P, solver, sstat, t0, on_infeasible, slack_weight, accuracy)


def _least_violating(P, solver, sstat, t0, on_infeasible, slack_weight, accuracy) -> QPResult:
    """The problem over ``[qd; s]`` with a slack on every slackable row."""
    n, m = P.n, P.G.shape[0]
    idx = np.flatnonzero(P.slackable)
    ns = idx.shape[0]
    H2 = np.zeros((n + ns, n + ns))
    H2[:n, :n] = P.H
    H2[n:, n:] = slack_weight * np.eye(ns)
    c2 = np.concatenate([P.c, np.zeros(ns)])
    G2 = np.zeros((m, n + ns))
    G2[:, :n] = P.G
    G2[idx, n + np.arange(ns)] = -1.0
    A2 = np.hstack([P.A, np.zeros((P.A.shape[0], ns))])
    lb2 = np.concatenate([P.lb, np.zeros(ns)])
    ub2 = np.concatenate([P.ub, np.full(ns, BIG)])
    x2, sstat2 = solver.solve(H2, c2, G2, P.h, A2, P.b, lb2, ub2)
    dt = time.perf_counter() - t0
    if x2 is None:
        z = np.zeros(n)
        return QPResult(
            z,
            "failed",
            dt,
            f"{sstat}; fallback {sstat2}",
            P.max_violation(z),
            np.zeros(m),
            ("<no least-violating solution: hard rows conflict>",),
            problem=P,
        )
    slack = np.zeros(m)
    slack[idx] = np.maximum(x2[n:], 0.0)
    cmd, k = (np.zeros(n), 0.0) if on_infeasible == "stop" else _into_hard_rows(P, x2[:n], accuracy)
    if k is None:
        why = f"{sstat}; the least-violating command misses a hard row zero misses too"
        z = np.zeros(n)
        return QPResult(
            z, "failed", dt, why, P.max_violation(z), slack, ("<hard rows>",), problem=P
        )
    if k < 1.0:
        sstat = f"{sstat}; least-violating command scaled by {k:.3g} into the hard rows"
    viol = P.violations(cmd)
    violated = tuple(P.labels[i] for i in np.flatnonzero(viol > accuracy))
    return QPResult(cmd, "infeasible", dt, sstat, P.max_violation(cmd), slack, violated, problem=P)


def _into_hard_rows(P: QPProblem, x: np.ndarray, accuracy: float):
    """(k x, k) with the largest ``k`` in [0, 1] for which ``k x`` keeps every hard row
    (non-slackable inequalities, bounds, equalities) within ``accuracy``; (x, None) when
    there is no such ``k``. Each row reads ``a k <= c``."""
    hard = ~P.slackable
    a = np.concatenate([P.G[hard] @ x, x, -x])
    c = np.concatenate([P.h[hard], P.ub, -P.lb])
    up, down = a > 0, a < 0
    if np.any(c[up] < -accuracy) or np.any(c[a == 0] < -accuracy):
        return x, None
    k_hi = float(np.min(np.maximum(c[up], 0.0) / a[up], initial=1.0))  # on the row, not past
    k_lo = float(np.max((c[down] + accuracy) / a[down], initial=0.0))
    if P.A.shape[0] and np.abs(P.A @ x - P.b).max() > accuracy:
        if np.abs(P.b).max() > accuracy:
            return x, None
        k_hi = min(k_hi, 0.0)  # A (k x) = b = 0 at k = 0 only
    if k_hi < max(k_lo, 0.0):
        return x, None
    return k_hi * x, k_hi
