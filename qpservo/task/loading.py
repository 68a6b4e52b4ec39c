"""Loading task files with errors a user can act on: every problem named with its key
path, its line in the YAML file and what to change (:class:`TaskError`)."""

from __future__ import annotations

import difflib
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel, ValidationError

from qpservo.errors import QPServoError


# --------------------------------------------------------------------------- errors
@dataclass(frozen=True)
class Problem:
    """One problem of a task file: where (key path, YAML line if known) and what."""

    path: str  # e.g. "phases[2].relation"; "" for the whole document
    message: str
    line: int | None = None  # 1-based line in the YAML file

    def __str__(self) -> str:
        where = self.path or "(top level)"
        if self.line is not None:
            where += f" (line {self.line})"
        first, *rest = self.message.splitlines() or [""]
        return "\n".join([f"{where}: {first}", *("    " + r for r in rest)])


class TaskError(QPServoError, ValueError):
    """An invalid task (file): ``.source`` (file name or ``<dict>``) and ``.problems``."""

    def __init__(self, source: str, problems: Sequence[Problem]):
        self.source = str(source)
        self.problems = tuple(problems)
        n = len(self.problems)
        head = f"{self.source}: {n} problem" + ("" if n == 1 else "s")
        body = "\n".join("  " + str(p).replace("\n", "\n  ") for p in self.problems)
        super().__init__(f"{head}\n{body}")

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.source, self.problems))


class RelationProblems(ValueError):
    """Raised by Task's validator; carries problems with their own key paths."""

    def __init__(self, problems: list[Problem]):
        self.problems = problems
        super().__init__("; ".join(f"{p.path}: {p.message}" for p in problems))


def _loc_path(loc: Sequence[Any]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _join_path(base: str, rel: str) -> str:
    if not base or not rel:
        return base or rel
    return base + rel if rel.startswith("[") else f"{base}.{rel}"


def _model_at(model: type[BaseModel], loc: Sequence[Any]) -> type[BaseModel] | None:
    """The pydantic model class found by walking ``loc`` from ``model`` (None if unknown)."""
    cur: Any = model
    for part in loc:
        if isinstance(part, int):
            continue  # list index: the element type was already unwrapped
        if not (isinstance(cur, type) and issubclass(cur, BaseModel)):
            return None
        field = cur.model_fields.get(str(part))
        if field is None:
            return None
        cur = _unwrap(field.annotation)
    return cur if isinstance(cur, type) and issubclass(cur, BaseModel) else None


def _unwrap(tp: Any) -> Any:
    """``list[Phase]`` -> ``Phase``, ``Phase | None`` -> ``Phase``."""
    for _ in range(4):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        origin = typing.get_origin(tp)
        if origin in (list, tuple, Sequence) or (origin is not None and len(args) == 1):
            tp = args[0] if args else tp
        else:
            break
    return tp


def problems_from_validation(
    exc: ValidationError, model: type[BaseModel], lines: Mapping[tuple, int] | None = None
) -> list[Problem]:
    out: list[Problem] = []
    for err in exc.errors(include_url=False):
        loc = tuple(err.get("loc", ()))
        ctx = err.get("ctx") or {}
        cause = ctx.get("error")
        if isinstance(cause, RelationProblems | TaskError):  # nested: paths relative to loc
            for p in cause.problems:
                path = _join_path(_loc_path(loc), p.path)
                out.append(Problem(path, p.message, _line_for(lines, path)))
            continue
        msg = str(err.get("msg", "invalid"))
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, ") :]
        kind = err.get("type", "")
        if kind == "extra_forbidden":
            parent = _model_at(model, loc[:-1])
            allowed = sorted(parent.model_fields) if parent is not None else []
            close = difflib.get_close_matches(str(loc[-1]), allowed, n=1)
            msg = f"unknown key {loc[-1]!r}" + (f"; did you mean {close[0]!r}?" if close else "")
            if allowed:
                msg += f" (allowed: {', '.join(allowed)})"
        elif kind == "missing":
            msg = "required key is missing"
        elif "input" in err and not isinstance(err["input"], dict | list):
            msg += f" (got {err['input']!r})"
        out.append(Problem(_loc_path(loc), msg, _line_for(lines, loc)))
    return out


def _line_for(lines: Mapping[tuple, int] | None, *locs: Any) -> int | None:
    if not lines:
        return None
    for loc in locs:
        key = _parse_path(loc) if isinstance(loc, str) else tuple(loc)
        while True:
            if key in lines:
                return lines[key]
            if not key:
                break
            key = key[:-1]
    return None


def _parse_path(path: str) -> tuple:
    out: list[Any] = []
    for part in path.replace("[", ".[").split("."):
        if not part:
            continue
        out.append(int(part[1:-1]) if part.startswith("[") else part)
    return tuple(out)


def yaml_line_index(text: str) -> tuple[dict[tuple, int], list[Problem]]:
    """Map key paths to 1-based YAML lines; report duplicate keys (which PyYAML hides)."""
    import yaml

    lines: dict[tuple, int] = {}
    problems: list[Problem] = []
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return lines, problems  # safe_load reports it
    stack: list[tuple[tuple, Any]] = [((), root)] if root is not None else []
    while stack:
        path, node = stack.pop()
        lines[path] = node.start_mark.line + 1
        if isinstance(node, yaml.MappingNode):
            seen: set[str] = set()
            for k, v in node.value:
                key = k.value
                if key in seen:
                    problems.append(
                        Problem(_loc_path((*path, key)), "duplicate key", k.start_mark.line + 1)
                    )
                seen.add(key)
                stack.append(((*path, key), v))
        elif isinstance(node, yaml.SequenceNode):
            for i, v in enumerate(node.value):
                stack.append(((*path, i), v))
    return lines, problems


def validate_as(cls: type[BaseModel], data: Any, *, source: str, lines=None) -> Any:
    try:
        return cls.model_validate(data)
    except ValidationError as exc:
        raise TaskError(source, problems_from_validation(exc, cls, lines)) from None
