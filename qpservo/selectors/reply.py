"""Safe parsing of a language model's reply: literals only, never ``eval``.

Replies come in the styles models write:

* the paper's appendix: ``name = {...}`` assignments whose strings span lines, split
  by code fences (not Python);
* JSON, fenced (```json) or bare, or what ``response_format`` structured output
  returns: one object whose keys are the same names;
* Python-literal dicts (single quotes, tuples), assigned or bare;
* any of these after a reasoning block (``<think>...</think>``, ``<reasoning>``),
  which is dropped first (see :func:`strip_reasoning`).

Each balanced ``{...}`` is cut out with a string-aware scanner, the habits models
have are repaired (line breaks inside strings, comments, ``...`` placeholders, bare
keys, ``u=`` / ``v=`` labels, curly quotes), and the result is read by
:func:`json.loads` or :func:`ast.literal_eval`, which accept literals only. Anything
else is a :class:`ReplyError` whose message is fit to send back to the model and
never shows an object's repr.

A point is ``(u, v)`` (tuple, list, ``{"u": .., "v": ..}``) or, where the prompt
numbered the points (``numbered=True``), the number of a listed point (``4``,
``"#4"``, ``{"number": 4}``), returned as an ``int``.
"""

from __future__ import annotations

import ast
import json
import math
import re
from typing import Any

from qpservo.errors import QPServoError
from relations.names import VIEWS

MAX_REPLY_CHARS = 50_000
MAX_LITERAL_CHARS = 20_000

Point = tuple[float, float] | int

_ASSIGN = re.compile(r"\b([A-Za-z_][A-Za-z0-9_]*)\s*=\s*\{")
_QUOTES = str.maketrans({"\u201c": '"', "\u201d": '"', "\u201e": '"', "\u2018": "'", "\u2019": "'"})
_TAGS = "think|thinking|reasoning|reason|thought"
_BLOCK = re.compile(rf"<({_TAGS})>.*?</\1\s*>", re.S | re.I)
_OPEN = re.compile(rf"<({_TAGS})>", re.I)
_CLOSE = re.compile(rf"</({_TAGS})\s*>", re.I)
_NUMBER = re.compile(r"^\s*#?\s*(\d{1,4})\s*$")
_LITERAL_NODES: tuple[type[ast.AST], ...] = (
    ast.Expression,
    ast.Dict,
    ast.Tuple,
    ast.List,
    ast.Set,
    ast.Constant,
)
_LITERAL_NODES += (ast.UnaryOp, ast.USub, ast.UAdd, ast.Load)


class ReplyError(QPServoError, ValueError):
    """The reply could not be used; the message says what to fix (sent back on retry)."""


def one_line(text: str, limit: int = 300) -> str:
    """``text`` on one line (whitespace runs collapsed), at most ``limit`` characters."""
    s = " ".join(str(text).split())
    return s if len(s) <= limit else s[: limit - 1] + "\u2026"


def strip_reasoning(text: str) -> str:
    """The reply without its reasoning: ``<think>...</think>`` (and ``<thinking>``,
    ``<reasoning>``, ``<reason>``, ``<thought>``) blocks are removed; a closing tag
    without its opening one (a chat template that put ``<think>`` in the prompt) drops
    everything before it; an opening tag never closed means the reply holds no answer."""
    out = _BLOCK.sub("", text)
    closes = list(_CLOSE.finditer(out))
    if closes:
        out = out[closes[-1].end() :]
    m = _OPEN.search(out)
    if m:
        if not out[: m.start()].strip():
            raise ReplyError(
                f"the reply is only reasoning: <{m.group(1)}> is never closed (the model ran "
                "out of tokens? raise selector.max_tokens); give the answer after the reasoning"
            )
        out = out[: m.start()]
    if not out.strip():
        raise ReplyError("the reply has no answer after its reasoning block")
    return out


def _strip_fences(text: str) -> str:
    """Drop code-fence lines (```python, ```json, ```), keeping their content."""
    return "\n".join(ln for ln in text.splitlines() if not ln.strip().startswith("```"))


def _balanced(text: str, start: int) -> tuple[str, int]:
    """The ``{...}`` starting at ``text[start] == '{'`` with strings respected.

    Line breaks inside strings become spaces; ``#`` comments outside strings are
    dropped. Returns (literal text, index after it)."""
    out: list[str] = []
    depth = 0
    quote: str | None = None
    i = start
    while i < len(text):
        ch = text[i]
        if quote:
            if ch == "\\" and i + 1 < len(text):
                out.append(text[i : i + 2])
                i += 2
                continue
            if ch == quote:
                quote = None
            out.append(" " if ch in "\r\n" else ch)
        elif ch in "\"'":
            quote = ch
            out.append(ch)
        elif ch == "#":
            j = text.find("\n", i)
            i = len(text) if j < 0 else j
            continue
        else:
            if ch in "{[(":
                depth += 1
            elif ch in "}])":
                depth -= 1
            out.append(ch)
            if depth == 0:
                return "".join(out), i + 1
        i += 1
        if len(out) > MAX_LITERAL_CHARS:
            raise ReplyError(f"a dict literal is longer than {MAX_LITERAL_CHARS} characters")
    raise ReplyError("a dict literal is not closed (missing '}')")


def _outside_strings(src: str, fn) -> str:
    """Apply ``fn`` to the parts of ``src`` that are not inside string literals."""
    parts = re.split(r"(\"(?:[^\"\\]|\\.)*\"|'(?:[^'\\]|\\.)*')", src)
    return "".join(p if i % 2 else fn(p) for i, p in enumerate(parts))


def _repair(src: str) -> str:
    def fix(code: str) -> str:
        code = code.replace("...", " ").replace("\u2026", " ")
        code = re.sub(r"\b[uvxy]\s*=\s*", "", code)  # (u=303, v=160)
        code = re.sub(r"([{,]\s*)([A-Za-z_][A-Za-z0-9_]*)\s*:", r'\1"\2":', code)  # bare keys
        code = re.sub(r",\s*,", ",", code)
        return code

    return _outside_strings(src, fix)


def _why_not_literal(src: str) -> str:
    """What keeps ``src`` from being a literal, in words (no reprs)."""
    try:
        tree = ast.parse(src, mode="eval")
    except SyntaxError as exc:
        return f"it is not valid syntax ({exc.msg}, column {exc.offset})"
    except (ValueError, MemoryError, RecursionError):
        return "it is nested too deeply or holds invalid characters"
    for node in ast.walk(tree):
        if not isinstance(node, _LITERAL_NODES):
            seg = ast.get_source_segment(src, node) or ""
            return f"it contains an expression ({type(node).__name__}: `{one_line(seg, 60)}`)"
    return "it is not a plain literal"


def _read_literal(lit: str) -> Any:
    """A ``{...}`` text -> its value (JSON, else a Python literal), or ReplyError."""
    try:
        return json.loads(lit)
    except (ValueError, RecursionError):
        pass
    src = _repair(lit)
    try:
        return ast.literal_eval(src)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        raise ReplyError(_why_not_literal(src)) from None


class Found(dict):
    """{name: value} of a reply's answer dicts; ``bad`` holds {name: why} for the ones
    that could not be read (reported only when that name is needed)."""

    def __init__(self, *a: Any, bad: dict[str, str] | None = None) -> None:
        super().__init__(*a)
        self.bad = dict(bad or {})


def parse_assignments(text: str) -> Found:
    """The answer dicts of a reply -> {name: value} (later ones win).

    ``name = {...}`` assignments give ``name``; a bare JSON / Python dict (fenced or
    not) contributes its own string keys. The reasoning block is dropped first."""
    if not isinstance(text, str):
        raise ReplyError(f"the reply is not text ({type(text).__name__})")
    if len(text) > MAX_REPLY_CHARS:
        raise ReplyError(f"the reply is longer than {MAX_REPLY_CHARS} characters")
    body = strip_reasoning(text)
    # as written first: a curly quote may be part of a (straight-quoted) name
    try:
        first: Found | None = _parse_dicts(_strip_fences(body))
    except ReplyError:
        first = None
    if first is not None and not first.bad:
        return first
    try:
        second = _parse_dicts(_strip_fences(body.translate(_QUOTES)))
    except ReplyError:
        if first is None:
            raise
        return first
    if first is None or len(second.bad) < len(first.bad):
        return second
    return first


def _parse_dicts(body: str) -> Found:
    found: dict[str, Any] = {}
    bad: dict[str, str] = {}
    pos = 0
    while pos < len(body):
        m = _ASSIGN.search(body, pos)
        brace = body.find("{", pos)
        if brace < 0:
            break
        if m is not None and m.end() - 1 == brace:  # name = {...}
            name = m.group(1)
            lit, pos = _balanced(body, brace)
            try:
                value = _read_literal(lit)
            except ReplyError as exc:
                bad[name] = f"the dict assigned to {name} is not a literal: {exc}"
                continue
            if not isinstance(value, dict):
                bad[name] = f"{name} must be a dict"
                continue
            found[name] = value
            continue
        lit, pos = _balanced(body, brace)  # a bare {...}: JSON or a Python dict
        try:
            value = _read_literal(lit)
        except ReplyError as exc:
            bad["{...}"] = f"the {{...}} block is neither JSON nor a literal dict: {exc}"
            continue
        if isinstance(value, dict):
            found.update({k: v for k, v in value.items() if isinstance(k, str)})
    if not found:
        if bad:
            raise ReplyError(
                "; ".join(bad.values()) + '; write it as {"name": (u, v), ...} with quoted '
                "names and numeric points (or as JSON)"
            )
        raise ReplyError(
            "no answer found: no `name = {...}` dict and no JSON object in the reply; answer "
            "only with the requested assignments in the output format"
        )
    return Found(found, bad=bad)


def _number(value: Any) -> int | None:
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    if isinstance(value, str):
        m = _NUMBER.match(value)
        return int(m.group(1)) if m else None
    if isinstance(value, dict):
        for key in ("number", "id", "index", "point_number"):
            if key in value:
                return _number(value[key])
    return None


def as_point(value: Any, where: str, *, numbered: bool = False) -> Point:
    """A (u, v) pair of finite numbers (tuple, list, {'u','v'} or {'point': ..}), or
    with ``numbered`` the number of a listed point (an int)."""
    if numbered:
        n = _number(value)
        if n is not None:
            return n
    if isinstance(value, dict) and "point" in value:
        return as_point(value["point"], where, numbered=numbered)
    if isinstance(value, dict) and {"u", "v"} <= set(value):
        value = (value["u"], value["v"])
    if (
        not isinstance(value, (tuple, list))
        or len(value) != 2
        or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)
    ):
        what = "the number of a listed point or " if numbered else ""
        raise ReplyError(
            one_line(f"{where}: expected {what}a point (u, v) of two numbers, got {value!r}")
        )
    u, v = float(value[0]), float(value[1])
    if not (math.isfinite(u) and math.isfinite(v)):
        raise ReplyError(f"{where}: point ({u}, {v}) is not finite")
    return u, v


def point_dict(value: Any, where: str, *, numbered: bool = False) -> dict[str, Point]:
    """{name: point} from a dict name -> point, a list of {"name": .., point fields}
    objects (structured output), or with ``numbered`` a list of numbers."""
    if isinstance(value, list):
        value = _listed(value, where, numbered=numbered)
    if not isinstance(value, dict) or not value:
        raise ReplyError(f"{where}: expected a non-empty dict name -> (u, v)")
    out = {}
    for k, p in value.items():
        if not isinstance(k, str):
            raise ReplyError(one_line(f"{where}: point names must be strings, got {k!r}"))
        out[k] = as_point(p, f"{where}[{k!r}]", numbered=numbered)
    return out


def _listed(items: list, where: str, *, numbered: bool) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for i, it in enumerate(items):
        if isinstance(it, dict) and isinstance(it.get("name"), str):
            rest = {k: v for k, v in it.items() if k != "name"}
            out[it["name"]] = rest
        elif numbered and _number(it) is not None:
            out[f"#{_number(it)}"] = it
        else:
            raise ReplyError(
                f'{where}[{i}]: expected {{"name": ..., "u": ..., "v": ...}}'
                + (' or {"name": ..., "number": ...}' if numbered else "")
            )
    return out


def _pick(found: dict[str, Any], *names: str) -> Any:
    for n in names:
        if n in found:
            return found[n]
    bad = getattr(found, "bad", {})
    for n in names:
        if n in bad:
            raise ReplyError(bad[n])
    return None


def parse_object_reply(text: str, obj: str, *, numbered: bool = False) -> tuple[dict, dict]:
    """-> (feature points, core points) of ``obj`` ('peg' or 'hole'), unvalidated."""
    found = parse_assignments(text)
    feats = _pick(found, f"{obj}_feature_points", "feature_points")
    core = _pick(found, f"{obj}_core_points", "core_points")
    if feats is None or core is None:
        raise ReplyError(
            f"the reply must assign {obj}_feature_points = {{...}} and {obj}_core_points = "
            f"{{...}}; found only {sorted(found)}"
        )
    return (
        point_dict(feats, f"{obj}_feature_points", numbered=numbered),
        point_dict(core, f"{obj}_core_points", numbered=numbered),
    )


def parse_relation_reply(
    text: str, views: tuple[str, ...] = VIEWS, *, numbered: bool = False
) -> dict[str, Any]:
    """-> {'peg': {view: (name, point)}, 'hole': {...}, 'relations': {phase: text}}.

    Per-view assignments are ``peg_feature_left = {...}`` (a one-entry dict, or
    ``{"name": .., "number": ..}``); a reply with a single unsuffixed
    ``peg_feature = {...}`` (the paper's one-view format) fills the first view.
    """
    found = parse_assignments(text)
    out: dict[str, Any] = {"peg": {}, "hole": {}}
    for obj in ("peg", "hole"):
        for view in views:
            d = _pick(found, f"{obj}_feature_{view}", f"{obj}_feature_{view[0]}")
            if d is None and view == views[0]:
                d = _pick(found, f"{obj}_feature")
            if d is None:
                continue
            if isinstance(d, dict) and isinstance(d.get("name"), str):
                d = [d]
            pts = point_dict(d, f"{obj}_feature_{view}", numbered=numbered)
            if len(pts) != 1:
                raise ReplyError(
                    f"{obj}_feature_{view}: give exactly one point (one tracked point per "
                    f"object and view), got {len(pts)}"
                )
            out[obj][view] = next(iter(pts.items()))
    rel = _pick(found, "relations")
    if not isinstance(rel, dict):
        raise ReplyError('the reply must assign relations = {"approach": "...", ...}')
    relations = {}
    for k, t in rel.items():
        if not isinstance(k, str) or not isinstance(t, str):
            raise ReplyError(
                one_line(
                    f"relations: each phase must map to a relation string, got {k!r}: "
                    f"{type(t).__name__}"
                )
            )
        relations[k] = " ".join(t.split())
    out["relations"] = relations
    return out
