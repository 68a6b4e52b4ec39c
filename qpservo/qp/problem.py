"""Stack an objective and constraint providers into one QP.

``build(objective, providers, ctx)`` returns the :class:`QPProblem` (inspectable: every row
has a label and its provider; labels are made when first asked for, not on every tick).
Inequality rows are scaled to unit norm, so violations are in the units of ``qd``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from qpservo.qp.types import Bounds, Constraint, Equality, Objective, Provider, TickContext

BIG = 1e20  # "no bound" for the variable bounds


def _flat_labels(parts: tuple[tuple[str, int, tuple[str, ...]], ...]) -> tuple[str, ...]:
    out: list[str] = []
    for name, count, labels in parts:
        out.extend(labels or (f"{name}[{i}]" for i in range(count)))
    return tuple(out)


@dataclass(frozen=True)
class QPProblem:
    """``min 1/2 x^T H x + c^T x  s.t.  G x <= h,  A x = b,  lb <= x <= ub``."""

    H: np.ndarray  # (n, n)
    c: np.ndarray  # (n,)
    G: np.ndarray  # (m, n), unit-norm rows
    h: np.ndarray  # (m,)
    A: np.ndarray  # (k, n)
    b: np.ndarray  # (k,)
    lb: np.ndarray  # (n,)
    ub: np.ndarray  # (n,)
    row_scale: np.ndarray  # (m,) the norm each row was divided by
    #: (provider name, row count, labels or ()) per inequality / equality block
    label_parts: tuple[tuple[str, int, tuple[str, ...]], ...] = ()
    eq_label_parts: tuple[tuple[str, int, tuple[str, ...]], ...] = ()
    #: per inequality block: may its rows get a slack in the least-violating problem
    slack_parts: tuple[bool, ...] = ()

    @property
    def n(self) -> int:
        return int(self.H.shape[0])

    @cached_property
    def slackable(self) -> np.ndarray:
        """(m,) bool: the rows that may get a slack in the least-violating problem."""
        counts = [m for _, m, _ in self.label_parts]
        return np.repeat(np.array(self.slack_parts, dtype=bool), counts)

    @cached_property
    def labels(self) -> tuple[str, ...]:
        """(m,) inequality row labels."""
        return _flat_labels(self.label_parts)

    @cached_property
    def eq_labels(self) -> tuple[str, ...]:
        """(k,) equality row labels."""
        return _flat_labels(self.eq_label_parts)

    def violations(self, x: np.ndarray) -> np.ndarray:
        """Per inequality row ``max(0, G x - h)`` (m,) [units of qd]."""
        return np.maximum(self.G @ x - self.h, 0.0)

    def max_violation(self, x: np.ndarray) -> float:
        """Largest violation of any hard row: inequalities, bounds and equalities."""
        v = 0.0
        if self.G.shape[0]:
            v = max(v, float(np.max(self.G @ x - self.h)))
        v = max(v, float(np.max(self.lb - x)), float(np.max(x - self.ub)))
        if self.A.shape[0]:
            v = max(v, float(np.max(np.abs(self.A @ x - self.b))))
        return max(v, 0.0)

    def describe(self, x: np.ndarray | None = None) -> str:
        """One line per row: label, slack ``h - G x`` (if ``x``), for debugging."""
        lines = []
        for i, lab in enumerate(self.labels):
            s = "" if x is None else f" slack {self.h[i] - self.G[i] @ x:+.3g}"
            lines.append(f"{lab}: h {self.h[i]:+.4g}{s}")
        return "\n".join(lines)


def build(objective: Objective, providers: list[Provider], ctx: TickContext) -> QPProblem:
    """Stack every provider's rows (bounds are intersected elementwise)."""
    n = ctx.n
    Gs: list[np.ndarray] = []
    hs: list[np.ndarray] = []
    parts: list[tuple[str, int, tuple[str, ...]]] = []
    slack: list[bool] = []
    As: list[np.ndarray] = []
    bs: list[np.ndarray] = []
    eq_parts: list[tuple[str, int, tuple[str, ...]]] = []
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None
    for p in providers:
        r = p.rows(ctx)
        if r is None:
            continue
        if isinstance(r, Constraint):
            m = r.h.shape[0]
            if r.G.shape != (m, n):
                raise ValueError(f"provider {p.name}: G {r.G.shape} does not match h/n")
            Gs.append(r.G)
            hs.append(r.h)
            parts.append((p.name, m, r.labels))
            slack.append(p.slackable)
        elif isinstance(r, Equality):
            As.append(r.A)
            bs.append(r.b)
            eq_parts.append((p.name, r.b.shape[0], r.labels))
        elif isinstance(r, Bounds):
            if lb is None or ub is None:
                lb, ub = np.array(r.lower, dtype=float), np.array(r.upper, dtype=float)
            else:
                np.maximum(lb, r.lower, out=lb)
                np.minimum(ub, r.upper, out=ub)
        else:
            raise TypeError(f"provider {p.name} returned {type(r).__name__}")
    G = np.concatenate(Gs) if Gs else np.zeros((0, n))
    h = np.concatenate(hs) if hs else np.zeros(0)
    scale = np.sqrt(np.einsum("ij,ij->i", G, G))
    if scale.size and scale.min() < 1e-12:
        scale[scale < 1e-12] = 1.0  # an all-zero row keeps its own units
    G /= scale[:, None]
    h /= scale
    return QPProblem(
        H=objective.H,
        c=objective.c,
        G=G,
        h=h,
        A=np.concatenate(As) if As else np.zeros((0, n)),
        b=np.concatenate(bs) if bs else np.zeros(0),
        lb=np.full(n, -BIG) if lb is None else lb,
        ub=np.full(n, BIG) if ub is None else ub,
        row_scale=scale,
        label_parts=tuple(parts),
        eq_label_parts=tuple(eq_parts),
        slack_parts=tuple(slack),
    )
