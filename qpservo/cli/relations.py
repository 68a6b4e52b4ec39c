"""``qpservo relations check`` and ``qpservo task check``.

Exit codes: 0 ok, 2 bad relation / bad task file / bad arguments.

    qpservo relations check "|u_peg - u_hole| < lateral and v_peg < v_hole - delta" \\
        --param lateral=50 --param delta=100
    qpservo relations check "u_peg = u_hole" --json
    echo "u_peg < 3" | qpservo relations check -
    qpservo task check tasks/*.yaml [--show] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any, TextIO

import relations
from qpservo.task.regions import empty_regions
from qpservo.task.spec import Task, TaskError

EXIT_OK = 0
EXIT_BAD = 2


def add_commands(subparsers: Any) -> None:
    """Register the ``relations`` and ``task`` command groups."""
    rel = subparsers.add_parser("relations", help="the relations DSL")
    rel_sub = rel.add_subparsers(dest="relations_command", metavar="SUBCOMMAND")
    rel.set_defaults(func=lambda args: _help(rel))
    check = rel_sub.add_parser(
        "check",
        help="compile a relation and print its rows",
        description="Compile a relation string and print its rows A s <= b / Aeq s = beq "
        "over the columns " + " ".join(relations.COLUMNS) + ". Exit 0 if it compiles, 2 if not.",
    )
    check.add_argument("text", help="the relation (quote it), or - to read it from stdin")
    check.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a named parameter, e.g. --param delta=100 (repeatable)",
    )
    check.add_argument("--json", action="store_true", help="print the rows as JSON")
    check.set_defaults(func=_relations_check)

    task = subparsers.add_parser("task", help="task files")
    task_sub = task.add_subparsers(dest="task_command", metavar="SUBCOMMAND")
    task.set_defaults(func=lambda args: _help(task))
    tcheck = task_sub.add_parser(
        "check",
        help="validate task files and compile their relations",
        description="Validate task files (schema, phases, params) and compile their literal "
        "relations and templates. Exit 0 if all are valid, 2 if any is not.",
    )
    tcheck.add_argument("files", nargs="+", help="task files (YAML)")
    tcheck.add_argument("--show", action="store_true", help="print every compiled row")
    tcheck.add_argument("--json", action="store_true", help="print a JSON summary")
    tcheck.set_defaults(func=_task_check)


def _help(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return EXIT_BAD


def _parse_params(items: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(f"--param expects NAME=VALUE, got {item!r}")
        try:
            v = float(value)
        except ValueError:
            raise ValueError(f"--param {name}: {value.strip()!r} is not a number") from None
        if not math.isfinite(v):
            raise ValueError(f"--param {name}: {value.strip()!r} is not finite")
        out[name] = v
    return out


# --------------------------------------------------------------------------- formatting
def format_rows(c: relations.Compiled, *, indent: str = "") -> str:
    """A readable table of a compiled relation's rows."""
    rows = c.rows()
    head = (
        f"{c.n_ineq} inequality row(s) A s <= b, {c.n_eq} equality row(s) Aeq s = beq; "
        f"columns: {' '.join(c.columns)}"
    )
    if not rows:
        return indent + head
    table = [("#", "kind", "view", "row", "strict", "span", "source")]
    for r in rows:
        table.append(
            (
                str(r.index),
                r.kind,
                r.view,
                str(r),
                "yes" if r.strict else "no",
                f"{r.span[0]}-{r.span[1]}",
                " ".join(r.source.split()),
            )
        )
    widths = [max(len(row[i]) for row in table) for i in range(len(table[0]))]
    lines = [indent + head]
    for j, row in enumerate(table):
        lines.append(
            indent + "  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip()
        )
        if j == 0:
            lines.append(indent + "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _relations_check(args: argparse.Namespace, *, out: TextIO | None = None) -> int:
    out = out or sys.stdout
    try:
        params = _parse_params(args.param)
    except ValueError as exc:
        print(f"qpservo relations check: {exc}", file=sys.stderr)
        return EXIT_BAD
    text = sys.stdin.read() if args.text == "-" else args.text
    try:
        c = relations.compile(text, params)
    except relations.RelationError as exc:
        if args.json:
            print(json.dumps(_error_json(exc), indent=2), file=out)
        print(f"bad relation: {exc}", file=sys.stderr)
        return EXIT_BAD
    except ValueError as exc:  # bad params (e.g. a name that shadows a variable)
        print(f"qpservo relations check: {exc}", file=sys.stderr)
        return EXIT_BAD
    if args.json:
        print(json.dumps({"ok": True, **c.to_dict()}, indent=2), file=out)
    else:
        print(f"relation: {' '.join(text.split())}", file=out)
        if params:
            print("params: " + ", ".join(f"{k}={v:g}" for k, v in params.items()), file=out)
        print(format_rows(c), file=out)
    return EXIT_OK


def _error_json(exc: relations.RelationError) -> dict[str, Any]:
    return {
        "ok": False,
        "reason": exc.reason,
        "detail": exc.detail,
        "pos": exc.pos,
        "end": exc.end,
        "message": str(exc),
    }


def _task_check(args: argparse.Namespace, *, out: TextIO | None = None) -> int:
    out = out or sys.stdout
    report = [_check_file(path, args, out) for path in args.files]
    if args.json:
        print(json.dumps(report, indent=2), file=out)
    return EXIT_OK if all(r["ok"] for r in report) else EXIT_BAD


def _check_file(path: str, args: argparse.Namespace, out: TextIO) -> dict[str, Any]:
    """One task file: its JSON entry; a line (or the rows) on ``out``, problems on stderr."""
    from qpservo.task.eye_in_hand import EyeInHandTask, task_mode

    try:
        if task_mode(path) == "eye_in_hand":
            t = EyeInHandTask.from_yaml(path)
            if not args.json:
                keyed = "keyed" if t.port.keyed else "keyless"
                print(f"ok   {path}: eye-in-hand task {t.name!r} ({keyed} port)", file=out)
            return {"file": path, "ok": True, "task": t.name, "mode": t.mode}
        task = Task.from_yaml(path)
    except TaskError as exc:
        print(f"FAIL {exc}", file=sys.stderr)
        problems = [{"path": p.path, "line": p.line, "message": p.message} for p in exc.problems]
        return {"file": path, "ok": False, "problems": problems}
    empty = empty_regions(task)
    if empty:
        size = (task.scene.camera.width, task.scene.camera.height)
        msgs = [e.message(size) for e in empty]
        print(f"FAIL {path}: " + "; ".join(msgs), file=sys.stderr)
        return {"file": path, "ok": False, "problems": [{"message": m} for m in msgs]}
    lines = [f"ok   {path}: task {task.name!r}, {len(task.phases)} phases"]
    phases = [_describe_phase(task, ph, lines, show=args.show) for ph in task.phases]
    if not args.json:
        print("\n".join(lines), file=out)
    return {"file": path, "ok": True, "task": task.name, "phases": phases}


_SOURCES = {"literal": "relation", "selector": "from selector", "none": "no relation"}


def _describe_phase(task: Task, ph: Any, lines: list[str], *, show: bool) -> dict[str, Any]:
    """A phase's line(s) appended to ``lines``; returns its JSON entry."""
    compiled = task.compile_phase(ph.name) if ph.relation is not None else None
    template = task.compile_template(ph.name)
    c = compiled or template
    what = _SOURCES[ph.source]
    rows = f", {c.n_ineq} ineq + {c.n_eq} eq rows" if c is not None else ""
    shown = ph.relation or ph.template
    src = f": {' '.join(shown.split())}" if shown else ""
    if ph.source == "selector":
        what += " (template)" if template is not None else " (no template)"
    lines.append(f"       {ph.name} [{ph.kind}] {what}{rows}{src}")
    if show and c is not None:
        lines.append(format_rows(c, indent="         "))
    return {
        "name": ph.name,
        "kind": ph.kind,
        "source": ph.source,
        "relation": ph.relation,
        "template": ph.template,
        "compiled": c.to_dict() if c is not None else None,
    }
