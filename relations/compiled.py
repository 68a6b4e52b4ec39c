"""The result of compiling a relation: :class:`Compiled` (``A s <= b``, ``Aeq s = beq`` over
the fixed columns), its rows for display and JSON, and residuals for checking a state."""

from __future__ import annotations

import difflib
import math
import types
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from relations.ast import Relation, Span
from relations.names import COLUMNS, N_COLUMNS, VARIABLES, VIEWS, column_index

ViewLabel = str  # "left" | "right" | "both-mixed"


class Residuals(NamedTuple):
    """``ineq = A s - b`` (``<= 0`` where a row holds) and ``eq = Aeq s - beq``."""

    ineq: np.ndarray  # (m,)
    eq: np.ndarray  # (k,)


@dataclass(frozen=True, slots=True)
class Row:
    """One compiled row, for display and JSON."""

    kind: str  # "ineq" (a . s <= bound) or "eq" (a . s = bound)
    index: int  # row index in A (ineq) or Aeq (eq)
    coefficients: dict[str, float]  # non-zero coefficients by column name
    bound: float
    strict: bool
    view: ViewLabel
    span: Span
    source: str  # text[span[0]:span[1]]

    def __str__(self) -> str:
        op = "=" if self.kind == "eq" else ("<" if self.strict else "<=")
        return f"{format_linear(self.coefficients)} {op} {_num(self.bound)}"

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "index": self.index,
            "coefficients": dict(self.coefficients),
            "bound": self.bound,
            "strict": self.strict,
            "view": self.view,
            "span": list(self.span),
            "source": self.source,
        }


def _num(x: float) -> str:
    return f"{x:.12g}"


def format_linear(coefs: Mapping[str, float]) -> str:
    """``{"u_peg_l": 1, "u_hole_l": -1}`` -> ``"u_peg_l - u_hole_l"``."""
    parts: list[str] = []
    for name, c in coefs.items():
        sign = "-" if c < 0 else "+"
        mag = abs(c)
        term = name if mag == 1.0 else f"{_num(mag)}*{name}"
        parts.append(f"{sign} {term}" if parts else (f"-{term}" if c < 0 else term))
    return " ".join(parts) if parts else "0"


def read_only(x: np.ndarray) -> np.ndarray:
    x.setflags(write=False)
    return x


@dataclass(frozen=True, eq=False)
class Compiled:
    """A relation compiled to linear constraints over the fixed columns.

    With ``s`` the state in ``columns`` order (shape ``(8,)``, pixels)::

        A @ s <= b        (m rows; strict[i] records '<' vs '<=')
        Aeq @ s == beq    (k rows)

    Attributes:
        text: the relation exactly as given.
        A: ``(m, 8)`` inequality coefficients (read-only).
        b: ``(m,)`` inequality bounds [px] (read-only).
        strict: per inequality row, True if written with ``<`` or ``>``.
        views: per inequality row, ``"left"``, ``"right"`` or ``"both-mixed"``.
        spans: per inequality row, ``(start, end)`` of its comparison in ``text``.
        Aeq: ``(k, 8)`` equality coefficients (read-only).
        beq: ``(k,)`` equality right-hand sides [px] (read-only).
        eq_views, eq_spans: per equality row, as ``views``/``spans``.
        params: the parameter values used (read-only mapping).
        ast: the parsed :class:`~relations.ast.Relation`.
        columns: :data:`relations.names.COLUMNS`.
    """

    text: str
    A: np.ndarray
    b: np.ndarray
    strict: tuple[bool, ...]
    views: tuple[ViewLabel, ...]
    spans: tuple[Span, ...]
    Aeq: np.ndarray
    beq: np.ndarray
    eq_views: tuple[ViewLabel, ...]
    eq_spans: tuple[Span, ...]
    params: Mapping[str, float] = field(default_factory=lambda: types.MappingProxyType({}))
    ast: Relation | None = field(default=None, repr=False)
    columns: tuple[str, ...] = COLUMNS

    def __reduce__(self) -> tuple[Any, ...]:
        # picklable (the params mapping proxy is not): rebuild by compiling again
        return (_recompile, (self.text, dict(self.params)))

    # ---- sizes
    @property
    def n_ineq(self) -> int:
        """Number of inequality rows ``m``."""
        return int(self.A.shape[0])

    @property
    def n_eq(self) -> int:
        """Number of equality rows ``k``."""
        return int(self.Aeq.shape[0])

    def rows_in_view(self, view: str, *, eq: bool = False) -> np.ndarray:
        """Indices of the rows (equality rows if ``eq``) labelled ``view``.

        ``view`` is ``"left"``, ``"right"`` or ``"both-mixed"``.
        """
        labels = self.eq_views if eq else self.views
        return np.array([i for i, v in enumerate(labels) if v == view], dtype=int)

    # ---- evaluation
    def state(self, values: Mapping[str, float] | Any) -> np.ndarray:
        """The state vector ``s`` (shape ``(8,)``) from ``values``.

        ``values`` maps variable names to pixels; an unsuffixed name
        (``u_peg``) gives that quantity in both views, a suffixed one
        (``u_peg_l``/``u_peg_left``) overrides it in its view. An array-like of
        shape ``(8,)`` is taken as ``s`` in :data:`columns` order. Columns no row
        uses may be omitted.
        """
        if not isinstance(values, Mapping):
            s = np.asarray(values, dtype=float)
            if s.shape != (N_COLUMNS,):
                raise ValueError(f"expected a mapping or an array of shape (8,), got {s.shape}")
            return s
        s = np.full(N_COLUMNS, np.nan)
        explicit = np.zeros(N_COLUMNS, dtype=bool)
        for name, value in values.items():
            spec = VARIABLES.get(name)
            if spec is None:
                close = difflib.get_close_matches(str(name), list(VARIABLES), n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise ValueError(f"unknown variable {name!r} in values{hint}")
            v = float(value)
            if not math.isfinite(v):
                raise ValueError(f"value of {name!r} is not finite: {value!r}")
            q, view = spec
            for vw in VIEWS if view is None else (view,):
                col = column_index(q, vw)
                if view is not None:
                    if explicit[col] and s[col] != v:
                        raise ValueError(f"{COLUMNS[col]} is given twice with different values")
                    s[col], explicit[col] = v, True
                elif not explicit[col]:
                    s[col] = v
        used = np.any(self.A != 0, axis=0) | np.any(self.Aeq != 0, axis=0)
        missing = [COLUMNS[i] for i in range(N_COLUMNS) if used[i] and np.isnan(s[i])]
        if missing:
            raise ValueError(
                "missing values for " + ", ".join(missing) + " (give e.g. u_peg_l, or u_peg "
                "for both views)"
            )
        s[~used & np.isnan(s)] = 0.0
        return s

    def residuals(self, values: Mapping[str, float] | Any) -> Residuals:
        """``Residuals(ineq=A s - b, eq=Aeq s - beq)``; a row holds where ``ineq <= 0``."""
        s = self.state(values)
        return Residuals(self.A @ s - self.b, self.Aeq @ s - self.beq)

    def holds(self, values: Mapping[str, float] | Any, tol: float = 0.0) -> bool:
        """True if every row holds at ``values`` (see :meth:`state`).

        A non-strict row holds if its residual is ``<= tol``, a strict row if
        it is ``< tol`` (or ``<= tol`` when ``tol > 0``); an equality if
        ``|residual| <= tol``.
        """
        r = self.residuals(values)
        strict = np.asarray(self.strict, dtype=bool)
        if tol > 0:
            ok_ineq = bool(np.all(r.ineq <= tol))
        else:
            ok_ineq = bool(np.all(np.where(strict, r.ineq < tol, r.ineq <= tol)))
        return ok_ineq and bool(np.all(np.abs(r.eq) <= tol))

    # ---- inspection
    def row_coefficients(self, i: int, *, eq: bool = False) -> dict[str, float]:
        """Non-zero coefficients of inequality row ``i`` (equality row if ``eq``) by name."""
        row = (self.Aeq if eq else self.A)[i]
        return {COLUMNS[j]: float(row[j]) for j in range(N_COLUMNS) if row[j] != 0.0}

    def rows(self) -> tuple[Row, ...]:
        """Every row (inequalities first, then equalities) as :class:`Row`."""
        out = []
        for i in range(self.n_ineq):
            sp = self.spans[i]
            out.append(
                Row("ineq", i, self.row_coefficients(i), float(self.b[i]), self.strict[i],
                    self.views[i], sp, self.text[sp[0]:sp[1]])
            )  # fmt: skip
        for i in range(self.n_eq):
            sp = self.eq_spans[i]
            out.append(
                Row("eq", i, self.row_coefficients(i, eq=True), float(self.beq[i]), False,
                    self.eq_views[i], sp, self.text[sp[0]:sp[1]])
            )  # fmt: skip
        return tuple(out)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description: text, params, columns and every row."""
        return {
            "text": self.text,
            "params": dict(self.params),
            "columns": list(self.columns),
            "n_ineq": self.n_ineq,
            "n_eq": self.n_eq,
            "rows": [r.to_dict() for r in self.rows()],
        }

    def __str__(self) -> str:
        lines = [f"{self.n_ineq} inequality and {self.n_eq} equality rows for {self.text!r}"]
        lines += [f"  [{r.view}] {r}" for r in self.rows()]
        return "\n".join(lines)


def _recompile(text: str, params: dict[str, float]) -> Compiled:
    from relations.compiler import compile

    return compile(text, params)
