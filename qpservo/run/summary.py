"""The end-of-run table printed by ``qpservo run``."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def _selector_row(report: dict) -> tuple[str, list[str]]:
    """('llm' / 'geometric (fallback from llm)' ..., the fallback reasons)."""
    sel = report.get("selector") or {}
    used = report.get("selector_used") or sel.get("backend") or "?"
    asked = report.get("selector_requested") or sel.get("requested") or used
    why = list(report.get("selector_fallback") or sel.get("fallback") or [])
    if not why:
        return used, []
    if used == "geometric":
        return f"geometric (fallback from {asked})", why
    return f"{used} (partial fallback)", why


def _f(x: Any, nd: int = 2) -> str:
    return "–" if x is None else f"{x:.{nd}f}" if isinstance(x, float) else str(x)


def _pair(d: dict | None, nd: int = 2) -> str:
    d = d or {}
    return f"{_f(d.get('left'), nd)} / {_f(d.get('right'), nd)}"


def summary_rows(report: dict, selector: str) -> list[tuple[str, str]]:
    """The end-of-run table's (figure, value) rows."""
    phases = " → ".join(
        f"{p['name']} {p['end_s'] - p['start_s']:.1f}s"
        for p in report.get("phases") or []
        if p.get("end_s") is not None
    )
    tick = report.get("tick_ms") or {}
    return [
        ("status", f"{report.get('status')} ({report.get('stop_reason')})"),
        ("selector", selector),
        ("phases", phases),
        ("settled SSE L / R [px]", _pair(report.get("sse_px"))),
        ("true SSE L / R [px]", _pair(report.get("true_sse_px"))),
        ("true SSE, literal target L / R [px]", _pair(report.get("true_sse_literal_px"))),
        (
            "alignment end error L / R [px] (true)",
            f"{_pair(report.get('alignment_end_error_px'))} "
            f"({_pair(report.get('true_alignment_end_error_px'))})",
        ),
        ("alignment error at rim [mm]", _f(report.get("align_error_mm"))),
        ("max descent force [N]", _f(report.get("max_descent_force_N"), 1)),
        ("insertion depth [mm]", _f(report.get("insertion_depth_mm"), 1)),
        ("max constraint violation [px]", _f(report.get("max_constraint_violation_px"))),
        ("collisions before insertion", _f(report.get("collisions_before_insertion"))),
        ("tick median / p99 [ms]", f"{_f(tick.get('median'), 3)} / {_f(tick.get('p99'), 3)}"),
        ("QP median [ms]", _f((report.get("qp_ms") or {}).get("median"), 3)),
        ("render median [ms]", _f(report.get("render_ms"), 1)),
        (
            "sim / wall time [s]",
            f"{_f(report.get('sim_time_s'), 1)} / {_f(report.get('wall_time_s'), 1)}",
        ),
    ]


def print_summary(report: dict, out_dir: str | Path, *, video: bool = True) -> None:
    """The end-of-run table (names the selector used and any fallback)."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    used, why = _selector_row(report)
    verdict = "SUCCESS" if report.get("success") else "FAILED"
    if why:
        verdict += " (selector fell back)"
    tab = Table(title=f"qpservo run — {verdict}")
    tab.add_column("figure")
    tab.add_column("value", justify="right")
    rows = summary_rows(report, used)
    for k, v in rows:
        tab.add_row(escape(k), escape(v))  # "[px]" is not a style tag
    Console().print(tab)
    for line in why[:3]:
        print(f"selector fallback: {line}")
    if len(why) > 3:
        print(f"selector fallback: ... and {len(why) - 3} more (report.json)")
    names = ["error.png", "snapshots.png"] + (["episode.gif"] if video else [])
    present = [n for n in names if (Path(out_dir) / n).exists()]
    print(f"report: {out_dir}/report.json" + "".join(f", {n}" for n in present))


def progress_line(t: float, phase: str, rec: Any) -> str:
    """The live one-line status of a tick (``rec``: the servo's tick record)."""
    return (
        f"t={t:5.2f}s  {phase:<10} err L {rec.error_px['left']:7.2f} px"
        f"  R {rec.error_px['right']:7.2f} px  tick {1e3 * rec.tick_time_s:5.2f} ms"
        f"  qp {rec.status}"
    )
