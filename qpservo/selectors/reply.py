"""Safe parsing of a language model's reply: dict literals only, never ``eval``.

Replies look like the appendix of the paper::

    hole_feature_points = {
      "top_left": (303.00, 160.00), ...}
    relations = {
        "approach": "|u_peg - u_hole| < 50
        and v_peg > v_hole + 100", ...}

which is not Python (a string spans lines; blocks are split by code fences). The
parser finds ``name = {...}`` assignments, extracts each balanced ``{...}`` with a
string-aware scanner, repairs the habits models have (line breaks inside strings,
code fences and comments between lines, ``...`` placeholders, bare keys, ``u=`` /
``v=`` labels, curly quotes), and reads the result with :func:`ast.literal_eval`,
which accepts literals only. Anything else is a :class:`ReplyError` whose message is
fit to send back to the model.
"""

from __future__ import annotations

import ast
import math
import re
from typing import Any

from qpservo.errors import QPServoError
from relations.names import VIEWS

MAX_REPLY_CHARS = 50_000
MAX_LITERAL_CHARS = 20_000

_ASSIGN = re.compile(r"\b([A-Za-z_][A-Za-z0-9_]*)\s*=\s*\{")
_QUOTES = str.maketrans({"\u201c": '"', "\u201d": '"', "\u201e": '"', "\u2018": "'", "\u2019": "'"})


class ReplyError(QPServoError, ValueError):
    """The reply could not be used; the message says what to fix (sent back on retry)."""


def _strip_fences(text: str) -> str:
    """Drop code-fence lines (```python ... ```), keeping their content."""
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


def parse_assignments(text: str) -> dict[str, Any]:
    """All ``name = {...}`` dict literals of a reply -> {name: dict} (later ones win)."""
    if not isinstance(text, str):
        raise ReplyError(f"the reply is not text ({type(text).__name__})")
    if len(text) > MAX_REPLY_CHARS:
        raise ReplyError(f"the reply is longer than {MAX_REPLY_CHARS} characters")
    try:  # as written first: a curly quote may be part of a (straight-quoted) name
        return _parse_dicts(_strip_fences(text))
    except ReplyError:
        return _parse_dicts(_strip_fences(text.translate(_QUOTES)))


def _parse_dicts(body: str) -> dict[str, Any]:
    found: dict[str, Any] = {}
    pos = 0
    while True:
        m = _ASSIGN.search(body, pos)
        if not m:
            break
        lit, pos = _balanced(body, m.end() - 1)
        try:
            value = ast.literal_eval(_repair(lit))
        except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError) as exc:
            raise ReplyError(
                f"the dict assigned to {m.group(1)} is not a literal "
                f"({type(exc).__name__}: {str(exc)[:120]}); write it as "
                '{"name": (u, v), ...} with quoted names and numeric points'
            ) from None
        if not isinstance(value, dict):
            raise ReplyError(f"{m.group(1)} must be a dict")
        found[m.group(1)] = value
    if not found:
        raise ReplyError(
            "no `name = {...}` dict found in the reply; answer only with the requested "
            "assignments in the output format"
        )
    return found


def as_point(value: Any, where: str) -> tuple[float, float]:
    """A (u, v) pair of finite numbers, from a tuple/list (or a {'u':..,'v':..} dict)."""
    if isinstance(value, dict) and {"u", "v"} <= set(value):
        value = (value["u"], value["v"])
    if (
        not isinstance(value, (tuple, list))
        or len(value) != 2
        or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)
    ):
        raise ReplyError(f"{where}: expected a point (u, v) of two numbers, got {value!r}"[:300])
    u, v = float(value[0]), float(value[1])
    if not (math.isfinite(u) and math.isfinite(v)):
        raise ReplyError(f"{where}: point ({u}, {v}) is not finite")
    return u, v


def point_dict(value: Any, where: str) -> dict[str, tuple[float, float]]:
    """{name: (u, v)} with string names."""
    if not isinstance(value, dict) or not value:
        raise ReplyError(f"{where}: expected a non-empty dict name -> (u, v)")
    out = {}
    for k, p in value.items():
        if not isinstance(k, str):
            raise ReplyError(f"{where}: point names must be strings, got {k!r}")
        out[k] = as_point(p, f"{where}[{k!r}]")
    return out


def _pick(found: dict[str, Any], *names: str) -> Any:
    for n in names:
        if n in found:
            return found[n]
    return None


def parse_object_reply(text: str, obj: str) -> tuple[dict, dict]:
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
        point_dict(feats, f"{obj}_feature_points"),
        point_dict(core, f"{obj}_core_points"),
    )


def parse_relation_reply(text: str, views: tuple[str, ...] = VIEWS) -> dict[str, Any]:
    """-> {'peg': {view: (name, (u, v))}, 'hole': {...}, 'relations': {phase: text}}.

    Per-view assignments are ``peg_feature_left = {...}``; a reply with a single
    unsuffixed ``peg_feature = {...}`` (the paper's one-view format) fills the first view.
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
            pts = point_dict(d, f"{obj}_feature_{view}")
            if len(pts) != 1:
                raise ReplyError(
                    f"{obj}_feature_{view}: give exactly one point (one tracked point per "
                    f"object and view), got {len(pts)}"
                )
            out[obj][view] = next(iter(pts.items()))
    rel = found.get("relations")
    if not isinstance(rel, dict):
        raise ReplyError('the reply must assign relations = {"approach": "...", ...}')
    relations = {}
    for k, t in rel.items():
        if not isinstance(k, str) or not isinstance(t, str):
            raise ReplyError(
                f"relations: each phase must map to a relation string, got {k!r}: "
                f"{type(t).__name__}"
            )
        relations[k] = " ".join(t.split())
    out["relations"] = relations
    return out
