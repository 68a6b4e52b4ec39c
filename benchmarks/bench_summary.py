"""Figures across all episodes of a bench run (what the README quotes beside the tables).

    .venv/bin/python benchmarks/bench_summary.py runs/bench [--json out.json]

Per pair and controller: successes, peg-fixture contacts before insertion, the largest
relation violation once a relation held, infeasible ticks, the tracked and the true
(ground-truth) settled steady-state error (mean, and the true one's worst view), the true
error at alignment's end, alignment phases that ended on their settle timeout, the
alignment error where the peg crosses the rim (mean / max), the peak peg-fixture force of
the descent (``max_descent_force_N``, largest), the camera estimate's relative error
(median, initial -> final) and the wall time per episode.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def load(folder: str) -> list[dict]:
    path = Path(folder) / "episodes.json"
    if not path.exists():
        sys.exit(f"bench_summary: {path} not found (is {folder} a `qpservo bench --out` folder?)")
    rows = []
    for row in json.loads(path.read_text(encoding="utf-8")):
        job, report = row["job"], dict(row["report"])
        report["pair"], report["controller"] = job["pair"], job["controller"]  # also if crashed
        rows.append(report)
    return rows


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def _settle_timeout(report: dict) -> bool:
    return any(
        p.get("kind") == "alignment" and "settle timeout" in str(p.get("reason") or "")
        for p in report.get("phases") or []
    )


def _max(values: list[float]) -> float | None:
    return float(np.max(values)) if values else None


def _median(values: list[float]) -> float | None:
    return float(np.median(values)) if values else None


def summarize(reports: list[dict]) -> dict:
    """Per pair/controller figures. Counts, relation violations, ticks and wall time are over
    the episodes that finished (``status == "ok"``); the errors, the rim error and the
    descent force over every episode that measured them (an episode the safety monitor
    stopped in insertion still has its settled SSE and its descent force)."""
    out: dict = {}
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in reports:
        groups.setdefault((r["pair"], r["controller"]), []).append(r)
    for (task, ctrl), rs in sorted(groups.items()):
        done = [r for r in rs if r.get("status") == "ok"]

        def views(key: str, rows: list[dict] = rs) -> list[float]:
            return [
                r[key][v] for r in rows for v in ("left", "right") if r.get(key) and r[key].get(v)
            ]

        align = [r["align_error_mm"] for r in rs if r.get("align_error_mm") is not None]
        force = [r["max_descent_force_N"] for r in rs if r.get("max_descent_force_N") is not None]
        adaptive = ctrl == "adaptive"
        out[f"{task}/{ctrl}"] = {
            "episodes": len(rs),
            "finished": len(done),
            "successes": sum(bool(r.get("success")) for r in rs),
            "contacts_before_insertion": sum(r.get("collisions_before_insertion") or 0 for r in rs),
            "max_violation_px": _max([r.get("max_constraint_violation_px") or 0.0 for r in done]),
            "infeasible_ticks": sum(r.get("infeasible_ticks") or 0 for r in done),
            "ticks": sum(r.get("ticks") or 0 for r in done),
            "sse_px_mean": _mean(views("sse_px")),
            "true_sse_px_mean": _mean(views("true_sse_px")),
            "true_sse_px_max": _max(views("true_sse_px")),
            "true_alignment_end_error_px_mean": _mean(views("true_alignment_end_error_px")),
            "settle_timeouts": sum(_settle_timeout(r) for r in rs),
            "max_descent_force_N_max": _max(force),
            "align_error_mm_mean": _mean(align),
            "align_error_mm_max": _max(align),
            "estimate_error_initial_median": _median(views("estimate_error_initial"))
            if adaptive
            else None,
            "estimate_error_final_median": _median(views("estimate_error")) if adaptive else None,
            "wall_s_median": _median([r["wall_time_s"] for r in done if r.get("wall_time_s")]),
        }
    return out


def _f(x: float | None, width: int = 5, nd: int = 2) -> str:
    return f"{'-':>{width}}" if x is None else f"{x:{width}.{nd}f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", help="a `qpservo bench --out` folder")
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    args = ap.parse_args()
    summ = summarize(load(args.run))
    head = (
        f"{'pair/controller':20} {'ok':>7} {'contact':>7} {'viol px':>8} {'infeas':>11} "
        f"{'sse px':>6} {'true':>5} {'tmax':>5} {'t end':>5} {'s/o':>3} "
        f"{'align mm mean/max':>17} {'F max N':>7} {'M err init->final':>17} {'wall s':>6}"
    )
    print(head)
    for k, s in summ.items():
        est = (
            f"{s['estimate_error_initial_median']:.2f} -> {s['estimate_error_final_median']:.2f}"
            if s["estimate_error_final_median"] is not None
            else "-"
        )
        align = (
            f"{s['align_error_mm_mean']:.2f} / {s['align_error_mm_max']:.2f}"
            if s["align_error_mm_mean"] is not None
            else "-"
        )
        print(
            f"{k:20} {s['successes']:>3}/{s['episodes']:<3} {s['contacts_before_insertion']:>7} "
            f"{_f(s['max_violation_px'], 8, 3)} {s['infeasible_ticks']:>5}/{s['ticks']:<5} "
            f"{_f(s['sse_px_mean'], 6)} {_f(s['true_sse_px_mean'])} {_f(s['true_sse_px_max'])} "
            f"{_f(s['true_alignment_end_error_px_mean'])} {s['settle_timeouts']:>3} {align:>17} "
            f"{_f(s['max_descent_force_N_max'], 7, 1)} {est:>17} {_f(s['wall_s_median'], 6, 1)}"
        )
    print(
        "sse/true: settled SSE (tracked / true, mean of views); tmax: worst true view; t end: "
        "true error at alignment's end; s/o: settle timeouts; F max: largest descent force; "
        "errors and forces over every episode that measured them, the rest over finished ones"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(summ, indent=2), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
