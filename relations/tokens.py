"""Stage 2: normalised text -> tokens (``lark.Token``, offsets into the text).

A hand-written single-regex scanner. Besides splitting the text it
classifies the two roles of ``|`` (opening or closing an absolute value),
decides whether ``,`` joins clauses (outside parentheses) or separates
arguments, matches brackets, bounds the nesting depth, and rejects
constructs that are never valid with a specific reason (strings, attribute
access, ``or``, ``!=``, powers, non-finite literals, ...).

Token types: ``NUMBER NAME PLUS MINUS STAR SLASH LPAR RPAR BAR_OPEN BAR_CLOSE
COMMA AND LT LE GT GE EQ``.
"""

from __future__ import annotations

import math
import re
from typing import Final

from lark import Token

from relations.errors import RelationError

#: maximum bracket nesting (parentheses and |...| together)
MAX_DEPTH: Final = 64

_SCAN: Final = re.compile(
    r"(?P<ws>\s+)"
    r"|(?P<number>(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?)"
    r"|(?P<name>[A-Za-z_][A-Za-z_0-9]*)"
    r"|(?P<op><=|>=|==|=<|=>|!=|<>|&&|\*\*|.)",
    re.DOTALL,
)

_SIMPLE: Final[dict[str, str]] = {
    "+": "PLUS",
    "-": "MINUS",
    "*": "STAR",
    "/": "SLASH",
    "<": "LT",
    "<=": "LE",
    "\u2264": "LE",  # ≤
    "\u2a7d": "LE",  # ⩽
    ">": "GT",
    ">=": "GE",
    "\u2265": "GE",  # ≥
    "\u2a7e": "GE",  # ⩾
    "=": "EQ",
    "==": "EQ",
    "&&": "AND",
    "\u2227": "AND",  # ∧
}

_NOT_CONVEX_OPS: Final[dict[str, str]] = {
    "!=": "'!=' excludes a value: the allowed set (two half-spaces) is not convex; "
    "use < or > to pick one side",
    "<>": "'<>' excludes a value: the allowed set (two half-spaces) is not convex; "
    "use < or > to pick one side",
    "\u2260": "'\u2260' excludes a value: the allowed set (two half-spaces) is not convex; "
    "use < or > to pick one side",
    "\u2228": "'\u2228' (or) joins two regions, which is not convex; join clauses with 'and'",
}

_MALFORMED_OPS: Final[dict[str, str]] = {
    "=<": "'=<' is not an operator; write '<='",
    "=>": "'=>' is not an operator; write '>='",
    "&": "'&' is not an operator; join clauses with 'and'",
    "!": "'!' is not an operator",
    ";": "';' is not allowed; join clauses with 'and'",
    "[": "indexing ('[') is not allowed",
    "]": "indexing (']') is not allowed",
    "{": "braces are not allowed",
    "}": "braces are not allowed",
    "\\": "'\\' is not allowed",
}

_NOT_LINEAR_OPS: Final[dict[str, str]] = {
    "**": "powers ('**') are not linear",
    "^": "powers ('^') are not linear",
    "%": "modulo ('%') is not linear",
}

_QUOTES: Final = "\"'`\u201c\u201d\u2018\u2019"
_NON_FINITE_NAMES: Final = {"nan", "inf", "infinity"}
_OPERAND_END: Final = {"NUMBER", "NAME", "RPAR", "BAR_CLOSE"}


def _err(reason: str, detail: str, text: str, pos: int, end: int | None = None) -> RelationError:
    stop = end if end is not None else pos + 1
    return RelationError(reason, detail, text=text, pos=pos, end=stop)


def tokenize(text: str) -> tuple[Token, ...]:
    """Split normalised ``text`` into tokens; raise :class:`RelationError` on bad input."""
    sc = _Scanner(text)
    pos, n = 0, len(text)
    while pos < n:
        m = _SCAN.match(text, pos)
        assert m is not None  # the last alternative matches any character
        kind, value, end = m.lastgroup, m.group(), m.end()
        if kind == "number":
            sc.number(value, pos, end)
        elif kind == "name":
            sc.name(value, pos, end)
        elif kind != "ws":  # operator or stray character
            sc.operator(value, pos, end)
        pos = end
    if sc.stack:
        opener, at = sc.stack[-1]
        raise _err("malformed", f"this '{opener}' is never closed", text, at)
    return tuple(sc.out)


class _Scanner:
    """Token list and open brackets of one :func:`tokenize` call."""

    def __init__(self, text: str) -> None:
        self.text = text
        self.out: list[Token] = []
        self.stack: list[tuple[str, int]] = []  # open brackets: ("(" | "|", position)

    def emit(self, typ: str, value: str, pos: int, end: int) -> None:
        self.out.append(Token(typ, value, start_pos=pos, end_pos=end))

    @property
    def prev(self) -> str | None:
        return self.out[-1].type if self.out else None

    def number(self, value: str, pos: int, end: int) -> None:
        text = self.text
        if end < len(text) and (text[end].isalpha() or text[end] == "_"):
            raise _err(
                "malformed",
                f"a name right after the number {value!r}: write '*' for a product "
                "(e.g. '2 * u_peg')",
                text,
                end,
            )
        if not math.isfinite(float(value)):
            raise _err("not finite", f"the number {value!r} is not finite", text, pos, end)
        self.emit("NUMBER", value, pos, end)

    def name(self, value: str, pos: int, end: int) -> None:
        low = value.lower()
        if low == "and":
            self.emit("AND", value, pos, end)
        elif low == "or":
            raise _err(
                "not convex",
                "'or' joins two regions, which is not convex; join clauses with 'and'",
                self.text,
                pos,
                end,
            )
        elif low == "not":
            raise _err(
                "not convex",
                "'not' takes the complement of a region, which is not convex; "
                "flip the comparison instead",
                self.text,
                pos,
                end,
            )
        elif low in _NON_FINITE_NAMES:
            raise _err("not finite", f"{value!r} is not a finite number", self.text, pos, end)
        else:
            self.emit("NAME", value, pos, end)

    def operator(self, value: str, pos: int, end: int) -> None:
        text = self.text
        typ = _SIMPLE.get(value)
        if typ is not None:
            self.emit(typ, value, pos, end)
        elif value == "(":
            self._open("(", pos)
            self.emit("LPAR", value, pos, end)
        elif value == ")":
            self._close_paren(pos)
            self.emit("RPAR", value, pos, end)
        elif value == "|":
            self._bar(pos, end)
        elif value == ",":
            typ = "COMMA" if self.stack and self.stack[-1][0] == "(" else "AND"
            self.emit(typ, value, pos, end)
        elif value in _NOT_CONVEX_OPS:
            raise _err("not convex", _NOT_CONVEX_OPS[value], text, pos, end)
        elif value in _NOT_LINEAR_OPS:
            raise _err("not linear", _NOT_LINEAR_OPS[value], text, pos, end)
        elif value in _MALFORMED_OPS:
            raise _err("malformed", _MALFORMED_OPS[value], text, pos, end)
        elif value in _QUOTES:
            close = _find_closing_quote(text, pos)
            raise _err("malformed", "strings are not allowed", text, pos, close)
        elif value == ".":
            self._dot(pos, end)
        else:
            raise _err("malformed", f"unexpected character {value!r}", text, pos)

    def _open(self, opener: str, pos: int) -> None:
        self.stack.append((opener, pos))
        if len(self.stack) > MAX_DEPTH:
            raise _err("too deep", f"brackets nest deeper than {MAX_DEPTH}", self.text, pos)

    def _close_paren(self, pos: int) -> None:
        if not self.stack:
            raise _err("malformed", "this ')' closes nothing", self.text, pos)
        opener, at = self.stack[-1]
        if opener != "(":
            raise _err(
                "malformed",
                f"')' inside the |...| opened at character {at}: close the '|' first",
                self.text,
                pos,
            )
        self.stack.pop()

    def _bar(self, pos: int, end: int) -> None:
        """``|`` opens an absolute value, or closes one after a complete operand."""
        text, stack = self.text, self.stack
        if self.prev not in _OPERAND_END:
            self._open("|", pos)
            self.emit("BAR_OPEN", "|", pos, end)
        elif stack and stack[-1][0] == "|":
            stack.pop()
            self.emit("BAR_CLOSE", "|", pos, end)
        elif end < len(text) and text[end] == "|":
            raise _err(
                "not convex",
                "'||' (or) joins two regions, which is not convex; join clauses with 'and'",
                text,
                pos,
                pos + 2,
            )
        elif stack:
            raise _err(
                "malformed",
                f"'|' inside the '(' opened at character {stack[-1][1]}: close the ')' first",
                text,
                pos,
            )
        else:
            raise _err(
                "malformed",
                "'|' after a complete expression closes nothing (missing operator?)",
                text,
                pos,
            )

    def _dot(self, pos: int, end: int) -> None:
        if self.prev in ("NAME", "RPAR", "BAR_CLOSE", "NUMBER"):
            m2 = _SCAN.match(self.text, end)
            stop = m2.end() if m2 is not None and m2.lastgroup == "name" else end
            raise _err("malformed", "attribute access ('.') is not allowed", self.text, pos, stop)
        raise _err("malformed", "unexpected '.'", self.text, pos)


def _find_closing_quote(text: str, pos: int) -> int:
    for i in range(pos + 1, len(text)):
        if text[i] in _QUOTES:
            return i + 1
    return pos + 1
