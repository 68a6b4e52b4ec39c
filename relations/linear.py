"""Linear forms of DSL expressions: each expression node to ``sum_k c_k x_k + c0`` plus the
``|...|`` terms it holds, rejecting what is not linear (a product of two variable
expressions, division by one) or not finite, with the position of the offending part."""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from typing import Final

from relations.ast import Abs, Expr, Name, Neg, Num, Product, Span, Sum
from relations.errors import RelationError
from relations.names import N_COLUMNS, QUANTITIES, VARIABLES, allowed_names_text, column_index

# Variable keys inside the compiler: 0..7 are COLUMNS; 8 + i is QUANTITIES[i] in both views.
N_QUANTITIES: Final = len(QUANTITIES)
_KEY: Final[dict[str, int]] = {
    name: (column_index(q, v) if v is not None else N_COLUMNS + QUANTITIES.index(q))
    for name, (q, v) in VARIABLES.items()
}


class LinearForm:
    """An expression as ``lin . x + const + sum_i coef_i * |abs_i|`` (``abs_i`` affine)."""

    __slots__ = ("lin", "const", "abs")

    def __init__(
        self,
        lin: dict[int, float] | None = None,
        const: float = 0.0,
        abs_: list[tuple[float, dict[int, float], float, Span]] | None = None,
    ):
        self.lin = lin if lin is not None else {}
        self.const = const
        self.abs = abs_ if abs_ is not None else []

    def is_const(self) -> bool:
        return not self.abs and not any(self.lin.values())

    def scaled(self, k: float) -> LinearForm:
        return LinearForm(
            {i: c * k for i, c in self.lin.items()},
            self.const * k,
            [(c * k, a, a0, sp) for c, a, a0, sp in self.abs if c * k != 0.0],
        )

    def add(self, other: LinearForm, sign: float) -> LinearForm:
        lin = dict(self.lin)
        for i, c in other.lin.items():
            lin[i] = lin.get(i, 0.0) + sign * c
        abs_ = self.abs + [(sign * c, a, a0, sp) for c, a, a0, sp in other.abs]
        return LinearForm(lin, self.const + sign * other.const, abs_)

    def finite(self) -> bool:
        vals = [self.const, *self.lin.values()]
        for c, a, a0, _ in self.abs:
            vals += [c, a0, *a.values()]
        return all(math.isfinite(v) for v in vals)


class Context:
    __slots__ = ("text", "params")

    def __init__(self, text: str, params: Mapping[str, float]):
        self.text = text
        self.params = params

    def error(self, reason: str, detail: str, span: Span) -> RelationError:
        return RelationError(reason, detail, text=self.text, pos=span[0], end=span[1])


def linear_form(e: Expr, ctx: Context) -> LinearForm:
    if isinstance(e, Num):
        return LinearForm(const=e.value)
    if isinstance(e, Name):
        key = _KEY.get(e.id)
        if key is not None:
            return LinearForm({key: 1.0})
        if e.id in ctx.params:
            return LinearForm(const=ctx.params[e.id])
        raise ctx.error("unknown name", _unknown_name_detail(e.id, ctx.params), e.span)
    if isinstance(e, Neg):
        return linear_form(e.operand, ctx).scaled(-1.0)
    if isinstance(e, Abs):
        return _abs_form(e, ctx)
    if isinstance(e, Sum):
        acc = linear_form(e.terms[0], ctx)
        for sign, term in zip(e.signs[1:], e.terms[1:], strict=True):
            acc = acc.add(linear_form(term, ctx), float(sign))
        if not acc.finite():
            raise ctx.error("not finite", "the sum overflows to a non-finite number", e.span)
        return acc
    if isinstance(e, Product):
        return _product_form(e, ctx)
    raise TypeError(f"not an expression node: {e!r}")  # pragma: no cover


def _abs_form(e: Abs, ctx: Context) -> LinearForm:
    """``|e|`` of a linear ``e`` (a constant folds to its absolute value)."""
    inner = linear_form(e.operand, ctx)
    if inner.abs:
        raise ctx.error(
            "not convex",
            "|...| around an expression that itself contains |...| is not convex in "
            "general (||e| - c| < d is a ring); keep the inside of |...| linear",
            e.span,
        )
    if inner.is_const():
        return LinearForm(const=abs(inner.const))
    return LinearForm(abs_=[(1.0, inner.lin, inner.const, e.span)])


def _product_form(e: Product, ctx: Context) -> LinearForm:
    """Products and quotients with a constant side; anything else is not linear."""
    acc = linear_form(e.factors[0], ctx)
    start = e.factors[0].span[0]
    for op, factor in zip(e.ops[1:], e.factors[1:], strict=True):
        f = linear_form(factor, ctx)
        here = (start, factor.span[1])
        if op == "*":
            if acc.is_const():
                acc = f.scaled(acc.const)
            elif f.is_const():
                acc = acc.scaled(f.const)
            else:
                raise ctx.error(
                    "not linear",
                    "product of two expressions that both contain variables; "
                    "multiply only by numbers or parameters",
                    here,
                )
        else:
            if not f.is_const():
                raise ctx.error(
                    "not linear",
                    "division by an expression that contains variables; "
                    "divide only by numbers or parameters",
                    factor.span,
                )
            if f.const == 0.0:
                raise ctx.error("not finite", "division by zero", factor.span)
            acc = acc.scaled(1.0 / f.const)
        if not acc.finite():
            raise ctx.error("not finite", "the product overflows to a non-finite number", here)
    return acc


def _unknown_name_detail(name: str, params: Mapping[str, float]) -> str:
    candidates = list(VARIABLES) + list(params) + ["abs"]
    close = difflib.get_close_matches(name, candidates, n=1, cutoff=0.6)
    hint = f" did you mean {close[0]!r}?" if close else ""
    plist = ", ".join(sorted(params)) if params else "none given"
    return (
        f"unknown name {name!r};{hint} allowed variables: {allowed_names_text()}; "
        f"parameters: {plist}"
    )
