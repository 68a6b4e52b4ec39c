"""Stage 4: AST -> :class:`Compiled` linear constraints.

Semantics
---------
* ``L < R``, ``L <= R`` become the row ``L - R <= 0`` (``>``/``>=`` flip the
  sides); strict and non-strict both become ``<=``, the ``strict`` flag is
  kept. ``L = R`` (or ``==``) becomes an equality row. A chain
  ``a < b <= c`` is the two comparisons ``a < b`` and ``b <= c``.
* Every row is ``a . s <= b`` (or ``a . s = b``) over the fixed columns
  :data:`relations.names.COLUMNS`. A comparison that uses an unsuffixed name
  (``u_peg``) is instantiated once per view, the unsuffixed names taking that
  view; its rows are labelled ``"left"``/``"right"``, or ``"both-mixed"`` when a
  row has non-zero coefficients in both views (``u_peg_l - u_peg_r < 10``).
* ``|e|`` (or ``abs(e)``) of a linear ``e`` may appear with a non-negative
  coefficient on the small side of a ``<``/``<=`` (equivalently the large side
  of ``>``): then ``c1|e1| + ... + ck|ek| + f <= 0`` is exactly the ``2**k``
  rows ``±c1 e1 ± ... ± ck ek + f <= 0`` (``|e| < c`` gives two rows).
  Anywhere else (``|e| > c``, ``-|e| < c``, ``|e| = c``, ``||e| - 1| < 2``) the
  allowed set is not convex and the relation is rejected.
* Products and quotients are allowed when one side is a constant; dividing
  by a constant zero, or by anything that contains a variable, is rejected.
"""

from __future__ import annotations

import itertools
import math
import re
import types
from collections.abc import Mapping
from typing import Any, Final, NamedTuple

import numpy as np

from relations.ast import Comparison, Expr, Relation, Span
from relations.compiled import Compiled, ViewLabel, read_only
from relations.linear import N_QUANTITIES, Context, linear_form
from relations.names import (
    N_COLUMNS,
    VARIABLES,
    VIEWS,
)
from relations.parser import parse

#: at most this many |...| terms in one comparison (it expands into 2**k rows)
MAX_ABS_TERMS: Final = 8

_RESERVED: Final = {"and", "or", "not", "abs", "nan", "inf", "infinity"}
_IDENT: Final = re.compile(r"[A-Za-z_][A-Za-z_0-9]*\Z")


class _Row(NamedTuple):
    a: list[float]  # (8,)
    b: float
    strict: bool
    view: ViewLabel
    span: Span


def _instantiate(lin: dict[int, float]) -> list[list[float]]:
    """Per-view coefficient vectors: one if every name has a view, else one per view."""
    generic = any(k >= N_COLUMNS and c != 0.0 for k, c in lin.items())
    out = []
    for vi in range(len(VIEWS)) if generic else (None,):
        a = [0.0] * N_COLUMNS
        for k, c in lin.items():
            if c == 0.0:
                continue
            col = k if k < N_COLUMNS else (k - N_COLUMNS) + vi * N_QUANTITIES  # type: ignore[operator]
            a[col] += c
        out.append([x + 0.0 for x in a])  # x + 0.0 turns -0.0 into 0.0
    return out


def _view_label(a: list[float]) -> ViewLabel | None:
    left = any(a[:N_QUANTITIES])
    right = any(a[N_QUANTITIES:])
    if left and right:
        return "both-mixed"
    return "left" if left else ("right" if right else None)


def _emit(
    lin: dict[int, float],
    const: float,
    *,
    strict: bool,
    eq: bool,
    span: Span,
    ctx: Context,
    out: list[_Row],
) -> None:
    """Rows ``lin . x + const (<= or =) 0``, one per view when ``lin`` uses unsuffixed names."""
    b = -const + 0.0
    for a in _instantiate(lin):
        view = _view_label(a)
        if view is None:  # every coefficient cancelled in this view
            ok = (b == 0.0) if eq else (b > 0.0 or (b == 0.0 and not strict))
            if not ok:
                raise ctx.error(
                    "malformed",
                    "the variables cancel and what is left is always false",
                    span,
                )
            continue
        out.append(_Row(a, b, strict and not eq, view, span))


def _merge_abs(
    terms: list[tuple[float, dict[int, float], float, Span]],
) -> list[tuple[float, dict[int, float], float, Span]]:
    """Add up the coefficients of identical |e| terms (|e| = |-e|); drop zero ones.

    Convexity is decided on the net coefficient: ``2|e| - |e| < 3`` is ``|e| < 3``.
    """
    if len(terms) < 2:
        return terms
    merged: dict[tuple, list] = {}
    for c, a, a0, sp in terms:
        items = tuple(sorted((k, v) for k, v in a.items() if v != 0.0))
        if items and items[0][1] < 0.0:  # orient so that the first coefficient is positive
            items = tuple((k, -v) for k, v in items)
            a0 = -a0
        key = (items, a0 + 0.0)
        if key in merged:
            merged[key][0] += c
            if c < 0.0 and merged[key][4] is None:
                merged[key][4] = sp
        else:
            merged[key] = [c, dict(items), a0, sp, sp if c < 0.0 else None]
    # a net negative term is reported at a place where it was written with a minus
    return [
        (c, a, a0, neg if c < 0.0 and neg is not None else sp)
        for c, a, a0, sp, neg in merged.values()
        if c != 0.0
    ]


def _pair(
    left: Expr, op: str, right: Expr, ctx: Context, ineq: list[_Row], eqs: list[_Row]
) -> None:
    span = (left.span[0], right.span[1])
    lf, rf = linear_form(left, ctx), linear_form(right, ctx)
    if op in ("<", "<=", "="):
        g = lf.add(rf, -1.0)
    else:
        g = rf.add(lf, -1.0)
    if not g.finite():
        raise ctx.error("not finite", "the comparison overflows to a non-finite number", span)
    strict = op in ("<", ">")
    g.abs = _merge_abs(g.abs)
    if op == "=":
        if g.abs:
            raise ctx.error(
                "not convex",
                "an equality with |...| (|e| = c means e = c or e = -c) is not convex; "
                "use |e| <= c for a band, or e = c for one side",
                g.abs[0][3],
            )
        if not any(g.lin.values()):
            raise ctx.error("malformed", "this comparison has no variables (it is constant)", span)
        _emit(g.lin, g.const, strict=False, eq=True, span=span, ctx=ctx, out=eqs)
        return
    bad = [t for t in g.abs if t[0] < 0.0]
    if bad:
        if len(bad) == len(g.abs) and not any(g.lin.values()) and g.const == 0.0 and not strict:
            return  # 0 <= |e| (as in 0 <= |e| <= c): always true, no row needed
        raise ctx.error(
            "not convex",
            "|...| enters this comparison on the large side (or with a minus sign): "
            "|e| > c means e > c or e < -c, two separate regions; only |e| on the small "
            "side with a positive factor (|e| < c) is convex",
            bad[0][3],
        )
    if not g.abs and not any(g.lin.values()):
        raise ctx.error("malformed", "this comparison has no variables (it is constant)", span)
    if len(g.abs) > MAX_ABS_TERMS:
        raise ctx.error(
            "too long",
            f"{len(g.abs)} |...| terms in one comparison expand into 2**{len(g.abs)} rows; "
            f"at most {MAX_ABS_TERMS} are allowed",
            g.abs[MAX_ABS_TERMS][3],
        )
    if not g.abs:
        _emit(g.lin, g.const, strict=strict, eq=False, span=span, ctx=ctx, out=ineq)
        return
    for signs in itertools.product((1.0, -1.0), repeat=len(g.abs)):
        lin = dict(g.lin)
        const = g.const
        for s, (c, a, a0, _) in zip(signs, g.abs, strict=True):
            for i, ci in a.items():
                lin[i] = lin.get(i, 0.0) + s * c * ci
            const += s * c * a0
        _emit(lin, const, strict=strict, eq=False, span=span, ctx=ctx, out=ineq)


# --------------------------------------------------------------------------- API
def check_params(params: Mapping[str, Any] | None) -> Mapping[str, float]:
    """Validate caller-given parameters; return a read-only ``{name: float}``."""
    if params is None:
        return types.MappingProxyType({})
    if not isinstance(params, Mapping):
        raise TypeError(f"params must be a mapping of name -> number, not {type(params).__name__}")
    out: dict[str, float] = {}
    for name, value in params.items():
        if not isinstance(name, str) or not _IDENT.match(name) or name.lower() in _RESERVED:
            raise ValueError(f"parameter name {name!r} is not a usable name")
        if name in VARIABLES:
            raise ValueError(f"parameter {name!r} would shadow the variable of the same name")
        if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
            raise ValueError(f"parameter {name!r} must be a number, not {value!r}")
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"parameter {name!r} is not finite: {value!r}")
        out[name] = v
    return types.MappingProxyType(out)


def compile_ast(tree: Relation, text: str, params: Mapping[str, Any] | None = None) -> Compiled:
    """AST (from :func:`relations.parse`) -> :class:`Compiled` (``text`` for messages/spans)."""
    p = check_params(params)
    ctx = Context(text, p)
    ineq: list[_Row] = []
    eqs: list[_Row] = []
    for clause in tree.clauses:
        _clause(clause, ctx, ineq, eqs)

    def arrays(rows: list[_Row]) -> tuple[np.ndarray, np.ndarray]:
        if not rows:
            return read_only(np.zeros((0, N_COLUMNS))), read_only(np.zeros(0))
        return (
            read_only(np.array([r.a for r in rows], dtype=float)),
            read_only(np.array([r.b for r in rows], dtype=float)),
        )

    A, b = arrays(ineq)
    Aeq, beq = arrays(eqs)
    return Compiled(
        text=text,
        A=A,
        b=b,
        strict=tuple(r.strict for r in ineq),
        views=tuple(r.view for r in ineq),
        spans=tuple(r.span for r in ineq),
        Aeq=Aeq,
        beq=beq,
        eq_views=tuple(r.view for r in eqs),
        eq_spans=tuple(r.span for r in eqs),
        params=p,
        ast=tree,
    )


def _clause(c: Comparison, ctx: Context, ineq: list[_Row], eqs: list[_Row]) -> None:
    for i, op in enumerate(c.ops):
        _pair(c.operands[i], op, c.operands[i + 1], ctx, ineq, eqs)


def compile(text: str, params: Mapping[str, Any] | None = None) -> Compiled:  # noqa: A001
    """Relation text -> :class:`Compiled` (``A s <= b``, ``Aeq s = beq``).

    ``params`` maps parameter names (e.g. ``delta``) to numbers. Raises
    :class:`~relations.errors.RelationError` for any rejected text, and
    ``ValueError`` for bad ``params``.
    """
    p = check_params(params)
    return compile_ast(parse(text), text, p)
