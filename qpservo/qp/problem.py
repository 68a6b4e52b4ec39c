"""Stack an objective and constraint providers into one QP.

``build(objective, providers, ctx)`` returns the :class:`QPProblem` (inspectable: every row
has a label and its provider; labels are made when first asked for, not on every tick).
Inequality rows are scaled to unit norm, so violations are in the units of ``qd``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from qpservo.qp.types import Bounds, Constraint, Equality, Objective, Provider, TickContext

BIG = 1e20  # "no bound" for the variable bounds
NO_LOWER = -1e30  # the inequality rows' lower bound in the stacked form (none)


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
    #: the same rows stacked (what ``build`` allocates once; ``G``, ``A``, ``h``, ``b``,
    #: ``lb``, ``ub`` are views of these): ``lower <= C x <= upper`` with ``C = [I; G; A]``
    #: (n + m + k, n), ``upper = [ub; h; b]``, ``lower = [lb; NO_LOWER; b]``; None when the
    #: problem was put together by hand
    C: np.ndarray | None = None
    upper: np.ndarray | None = None
    lower: np.ndarray | None = None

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
    bounds: list[tuple[Provider, Bounds]] = []
    m = 0
    for p in providers:
        r = p.rows(ctx)
        if r is None:
            continue
        if isinstance(r, Constraint):
            mi = r.h.shape[0]
            if r.G.shape != (mi, n):
                raise ValueError(f"provider {p.name}: G {r.G.shape} does not match h/n")
            Gs.append(r.G)
            hs.append(r.h)
            parts.append((p.name, mi, r.labels))
            slack.append(p.slackable)
            m += mi
        elif isinstance(r, Equality):
            if r.A.shape != (r.b.shape[0], n):
                raise ValueError(f"provider {p.name}: A {r.A.shape} does not match b/n")
            As.append(r.A)
            bs.append(r.b)
            eq_parts.append((p.name, r.b.shape[0], r.labels))
        elif isinstance(r, Bounds):
            bounds.append((p, r))
        else:
            raise TypeError(f"provider {p.name} returned {type(r).__name__}")
    lb, ub = _intersect(bounds, n)
    # one allocation each for the rows, the upper and the lower bounds
    C = np.concatenate([_identity(n), *Gs, *As])
    upper = np.concatenate([ub, *hs, *bs])
    lower = np.concatenate([lb, _no_lower(m), *bs])
    G, h = C[n : n + m], upper[n : n + m]
    scale = _to_unit_rows(G, h)
    return QPProblem(
        H=objective.H,
        c=objective.c,
        G=G,
        h=h,
        A=C[n + m :],
        b=upper[n + m :],
        lb=lower[:n],
        ub=upper[:n],
        row_scale=scale,
        label_parts=tuple(parts),
        eq_label_parts=tuple(eq_parts),
        slack_parts=tuple(slack),
        C=C,
        upper=upper,
        lower=lower,
    )


def _to_unit_rows(G: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Divide the rows of ``G x <= h`` by their norms, in place; return the norms (m,)."""
    scale = np.vecdot(G, G)
    np.sqrt(scale, out=scale)
    if scale.shape[0] and np.minimum.reduce(scale) < 1e-12:
        scale[scale < 1e-12] = 1.0  # an all-zero row keeps its own units
    G /= scale[:, None]
    h /= scale
    return scale


def _intersect(bounds: list[tuple[Provider, Bounds]], n: int) -> tuple[np.ndarray, np.ndarray]:
    """The intersection ``(lower, upper)`` (n,) of the providers' bounds (none: +-BIG)."""
    if not bounds:
        return np.full(n, -BIG), np.full(n, BIG)
    for p, r in bounds:
        if r.lower.shape != (n,) or r.upper.shape != (n,):
            raise ValueError(f"provider {p.name}: bounds must have shape ({n},)")
    lb, ub = bounds[0][1].lower, bounds[0][1].upper
    for _, r in bounds[1:]:
        lb = np.maximum(lb, r.lower)
        ub = np.minimum(ub, r.upper)
    return lb, ub


@lru_cache(maxsize=16)
def _identity(n: int) -> np.ndarray:
    eye = np.eye(n)
    eye.setflags(write=False)
    return eye


@lru_cache(maxsize=64)
def _no_lower(m: int) -> np.ndarray:
    a = np.full(m, NO_LOWER)
    a.setflags(write=False)
    return a
