"""The paper's tables from many episodes: jobs, aggregation, Markdown/JSON output.

``plan_jobs`` lists pair x trial x rep x controller; ``aggregate`` turns episode
reports into one row per pair x trial x controller; ``markdown_tables`` prints
Tables I-III next to the paper's published numbers.
"""

from __future__ import annotations

import hashlib
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from relations.names import VIEWS

# Published figures of the seed paper (Tables I-III), for side-by-side comparison.
PAPER_SUCCESS = {  # Table II, per trial 1..3
    "cylinder": (1.00, 1.00, 0.90),
    "square": (1.00, 0.90, 0.90),
    "hexagon": (0.90, 0.90, 0.90),
    "mixed": (0.90, 0.90, 0.90),
}
PAPER_SSE = {  # Tables I/III, per trial: (left, right) [px]
    "calibrated": ((1.2, 1.3), (1.4, 2.5), (1.7, 1.5)),
    "adaptive": ((2.5, 1.8), (2.2, 2.7), (2.5, 2.8)),
}


@dataclass(frozen=True)
class Job:
    task_path: str
    pair: str
    trial: int  # 1-based, as the paper's tables
    rep: int
    controller: str
    seed: int
    selector: str = "geometric"
    out_dir: str | None = None
    regime: str | None = None  # the lighting bench's preset (qpservo.run.bench_lighting)
    segmenter: str | None = None  # ... and perception.segmenter


def episode_seed(pair: str, trial: int, rep: int) -> int:
    """Deterministic seed of one repetition; adaptive and calibrated share it."""
    digest = hashlib.sha256(f"{pair}/{trial}/{rep}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


def plan_jobs(
    tasks: Sequence[tuple[str, str]],
    *,
    trials: int,
    reps: int,
    controllers: Sequence[str] = ("adaptive", "calibrated"),
    selector: str = "geometric",
    out_dir: str | None = None,
) -> list[Job]:
    """``tasks``: (pair name, task file path). One job per pair x trial x rep x controller."""
    jobs = []
    for pair, path in tasks:
        for trial in range(1, trials + 1):
            for rep in range(reps):
                seed = episode_seed(pair, trial, rep)
                for ctrl in controllers:
                    name = f"{pair}-t{trial}-r{rep}-{ctrl}"
                    sub = None if out_dir is None else f"{out_dir}/episodes/{name}"
                    jobs.append(Job(path, pair, trial, rep, ctrl, seed, selector, sub))
    return jobs


def _mean(values: Iterable[Any]) -> float | None:
    a = [float(v) for v in values if v is not None]
    return float(np.mean(a)) if a else None


def insertion_fields(reps: Sequence[dict]) -> dict[str, Any]:
    """The rim and contact figures of a cell's episodes: alignment error at the rim (mean,
    max) [mm], contacts before insertion, the descent's peak force [N]."""
    return {
        "align_error_mm": _mean(r.get("align_error_mm") for r in reps),
        "align_error_mm_max": _max(r.get("align_error_mm") for r in reps),
        "collisions_before_insertion": sum(
            int(r.get("collisions_before_insertion") or 0) for r in reps
        ),
        "max_descent_force_N": _max(r.get("max_descent_force_N") for r in reps),
    }


def _max(values: Iterable[Any]) -> float | None:
    a = [float(v) for v in values if v is not None]
    return float(np.max(a)) if a else None


def _settle_timeouts(rep: dict) -> bool:
    """Whether the episode's alignment phase ended on its settle timeout."""
    return any(
        p.get("kind") == "alignment" and "settle timeout" in str(p.get("reason") or "")
        for p in rep.get("phases") or []
    )


def aggregate(results: Sequence[tuple[Job, dict]]) -> list[dict]:
    """One row per pair x trial x controller with the keys of ``bench.json``. ``sse_px`` /
    ``true_sse_px``: the settled steady-state error (tracked / ground truth), mean over
    alignment's final window; ``*_alignment_end_error_px``: the error at alignment's end."""
    groups: dict[tuple[str, int, str], list[dict]] = defaultdict(list)
    for job, rep in results:
        groups[(job.pair, job.trial, job.controller)].append(rep)
    rows = []
    for (pair, trial, ctrl), reps in sorted(groups.items()):

        def side_mean(key: str, side: str, reps=reps) -> float | None:
            return _mean((r.get(key) or {}).get(side) for r in reps)

        rows.append(
            {
                "pair": pair,
                "trial": trial,
                "controller": ctrl,
                "reps": len(reps),
                "success_rate": float(np.mean([bool(r.get("success")) for r in reps])),
                "sse_px": {s: side_mean("sse_px", s) for s in VIEWS},
                "true_sse_px": {s: side_mean("true_sse_px", s) for s in VIEWS},
                "true_sse_literal_px": {s: side_mean("true_sse_literal_px", s) for s in VIEWS},
                "alignment_end_error_px": {
                    s: side_mean("alignment_end_error_px", s) for s in VIEWS
                },
                "true_alignment_end_error_px": {
                    s: side_mean("true_alignment_end_error_px", s) for s in VIEWS
                },
                **insertion_fields(reps),
                "settle_timeouts": sum(_settle_timeouts(r) for r in reps),
                "max_constraint_violation_px": max(
                    (r.get("max_constraint_violation_px") or 0.0 for r in reps), default=None
                ),
                "crashed": sum(r.get("status") == "crashed" for r in reps),
            }
        )
    return rows


def _fmt(x: float | None, pct: bool = False) -> str:
    if x is None:
        return "–"
    return f"{100 * x:.0f}%" if pct else f"{x:.2f}"


def markdown_tables(rows: Sequence[dict]) -> str:
    """Tables II and I/III as Markdown, measured next to published."""
    by = {(r["pair"], r["trial"], r["controller"]): r for r in rows}
    pairs = sorted({r["pair"] for r in rows})
    trials = sorted({r["trial"] for r in rows})
    out = ["### Success rate (adaptive) — measured (paper)", ""]
    out.append("| Trial | " + " | ".join(pairs + ["mixed"]) + " |")
    out.append("|---" * (len(pairs) + 2) + "|")
    for t in trials:
        cells = []
        pooled = []
        for p in pairs:
            r = by.get((p, t, "adaptive"))
            paper = PAPER_SUCCESS.get(p, (None,) * 3)[t - 1] if t <= 3 else None
            cells.append(f"{_fmt(r['success_rate'] if r else None, True)} ({_fmt(paper, True)})")
            if r:
                pooled.append((r["success_rate"], r["reps"]))
        mixed = (sum(s * n for s, n in pooled) / sum(n for _, n in pooled)) if pooled else None
        paper_tasks = all(p in PAPER_SUCCESS for p in pairs)  # the paper's geometry only
        paper_mixed = PAPER_SUCCESS["mixed"][t - 1] if t <= 3 and paper_tasks else None
        cells.append(f"{_fmt(mixed, True)} ({_fmt(paper_mixed, True)})")
        out.append(f"| {t} | " + " | ".join(cells) + " |")
    out.append("")
    out.append("'mixed' pools every pair of the trial.")
    for pair in pairs:
        out += _sse_table(pair, trials, by)
    out += ["", "Settled SSE: mean over alignment's final window once the error has settled "]
    out[-1] += "(tracked / ground truth); the paper's figure in parentheses."
    return "\n".join(out) + "\n"


def _sse_table(pair: str, trials: Sequence[int], by: dict) -> list[str]:
    """One pair's settled steady-state error, tracked / true per view, and the rim figures."""
    out = ["", f"### Settled steady-state error [px], {pair}: tracked / true (paper)", ""]
    out.append(
        "| Trial | calibrated left | calibrated right | adaptive left | adaptive right "
        "| calibrated success | adaptive success | align error adaptive mean / max [mm] "
        "| max descent force adaptive [N] |"
    )
    out.append("|---" * 9 + "|")
    for t in trials:
        cells = []
        for ctrl in ("calibrated", "adaptive"):
            r = by.get((pair, t, ctrl))
            for k, side in enumerate(VIEWS):
                paper = PAPER_SSE[ctrl][t - 1][k] if t <= 3 and pair in PAPER_SUCCESS else None
                tracked = _fmt(r["sse_px"][side] if r else None)
                true = _fmt(r["true_sse_px"][side] if r else None)
                cells.append(f"{tracked} / {true} ({_fmt(paper)})")
        for ctrl in ("calibrated", "adaptive"):
            r = by.get((pair, t, ctrl))
            cells.append(_fmt(r["success_rate"] if r else None, True))
        r = by.get((pair, t, "adaptive"))
        cells.append(
            f"{_fmt(r['align_error_mm'] if r else None)} / "
            f"{_fmt(r.get('align_error_mm_max') if r else None)}"
        )
        cells.append(_fmt(r.get("max_descent_force_N") if r else None))
        out.append(f"| {t} | " + " | ".join(cells) + " |")
    return out


def job_dict(job: Job) -> dict:
    return asdict(job)
