"""``qpservo bench <peg-in-hole tasks> --lighting all --segmenters hsv,unet``: the
paper's bench per lighting regime x segmenter.

Each (task, regime, segmenter) becomes a derived task file (``scene.lighting`` and
``perception.segmenter`` set, validated as any task file) under ``OUT/tasks/``; its
jobs are the usual pair x trial x rep x controller (:func:`qpservo.run.bench.plan_jobs`,
the same seeds in every regime). One row per pair x regime x segmenter x controller:
success rate, the settled true steady-state error per view (the precision issue's
bound), the alignment error, contacts before insertion, the peak descent force, safe
stops and crashes.
"""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from qpservo.run.bench import Job, _fmt, _max, _mean, insertion_fields, plan_jobs
from qpservo.settings.lighting import LIGHTING_PRESETS

SEGMENTERS = ("hsv", "unet")


def parse_segmenters(text: str) -> list[str]:
    """Comma-separated ``perception.segmenter`` values (``hsv``, ``unet``)."""
    names = [x.strip() for x in text.split(",") if x.strip()]
    bad = [n for n in names if n not in SEGMENTERS]
    if bad or not names:
        raise ValueError(f"--segmenters: unknown segmenter(s) {bad}; some of {SEGMENTERS}")
    return names


def derived_task(path: str | Path, regime: str, segmenter: str, out_dir: str | Path) -> Path:
    """Write ``path`` with ``scene.lighting: regime`` and ``perception.segmenter`` to
    ``out_dir/tasks/<stem>-<regime>-<segmenter>.yaml`` (validated); returns its path."""
    from qpservo.task.spec import Task

    data = Task.from_yaml(path).to_dict()
    data.setdefault("scene", {})["lighting"] = regime
    data.setdefault("perception", {})["segmenter"] = segmenter
    task = Task.from_dict(data, source=f"{path} with lighting {regime}, segmenter {segmenter}")
    out = Path(out_dir) / "tasks" / f"{Path(path).stem}-{regime}-{segmenter}.yaml"
    out.parent.mkdir(parents=True, exist_ok=True)
    task.to_yaml(out)
    return out


def plan_lighting_jobs(
    paths: Sequence[str],
    regimes: Sequence[str],
    segmenters: Sequence[str],
    *,
    trials: int,
    reps: int,
    controllers: Sequence[str],
    selector: str,
    out_dir: str,
) -> list[Job]:
    """One job per task x regime x segmenter x trial x rep x controller; the seeds are
    the plain bench's (``episode_seed(pair, trial, rep)``), shared by every regime."""
    jobs = []
    for p in paths:
        pair = Path(p).stem
        for g in regimes:
            for seg in segmenters:
                task = derived_task(p, g, seg, out_dir)
                for j in plan_jobs(
                    [(pair, str(task))],
                    trials=trials,
                    reps=reps,
                    controllers=controllers,
                    selector=selector,
                ):
                    name = f"{pair}-{g}-{seg}-t{j.trial}-r{j.rep}-{j.controller}"
                    sub = f"{out_dir}/episodes/{name}"
                    jobs.append(dataclasses.replace(j, out_dir=sub, regime=g, segmenter=seg))
    return jobs


def _stopped(rep: dict) -> bool:
    return rep.get("status") == "failed" or "safe stop" in str(rep.get("stop_reason") or "")


def aggregate_stereo_lighting(results: Sequence[tuple[Job, dict]]) -> list[dict]:
    """One row per pair x regime x segmenter x controller (regimes in preset order)."""
    groups: dict[tuple[str, str, str, str], list[dict]] = defaultdict(list)
    for job, rep in results:
        groups[(job.pair, job.regime or "task", job.segmenter or "task", job.controller)].append(
            rep
        )

    def order(k):
        g = LIGHTING_PRESETS.index(k[1]) if k[1] in LIGHTING_PRESETS else -1
        return (k[0], g, k[2], k[3])

    rows = []
    for key in sorted(groups, key=order):
        reps = groups[key]
        sse = [r.get("true_sse_px") or {} for r in reps]
        worst = [max(v for v in x.values() if v is not None) for x in sse if any(x.values())]
        rows.append(
            {
                "pair": key[0],
                "regime": key[1],
                "segmenter": key[2],
                "controller": key[3],
                "episodes": len(reps),
                "success_rate": float(np.mean([bool(r.get("success")) for r in reps])),
                "true_sse_px_mean": _mean(worst),
                "true_sse_px_max": _max(worst),
                **insertion_fields(reps),
                "stopped": sum(_stopped(r) for r in reps),
                "crashed": sum(r.get("status") == "crashed" for r in reps),
                "stop_reasons": sorted({str(r.get("stop_reason")).split(":")[0] for r in reps}),
            }
        )
    return rows


def markdown_stereo_lighting(rows: Sequence[dict]) -> str:
    """The rows as one Markdown table."""
    out = [
        "| pair | regime | segmenter | controller | episodes | success | true SSE worst view "
        "mean / max [px] | align error mean / max [mm] | contacts before insertion "
        "| peak descent force [N] | stopped / crashed |",
        "|---" * 11 + "|",
    ]
    for r in rows:
        out.append(
            f"| {r['pair']} | {r['regime']} | {r['segmenter']} | {r['controller']} "
            f"| {r['episodes']} | {_fmt(r['success_rate'], True)} "
            f"| {_fmt(r['true_sse_px_mean'])} / {_fmt(r['true_sse_px_max'])} "
            f"| {_fmt(r['align_error_mm'])} / {_fmt(r['align_error_mm_max'])} "
            f"| {r['collisions_before_insertion']} | {_fmt(r['max_descent_force_N'])} "
            f"| {r['stopped']} / {r['crashed']} |"
        )
    return "\n".join(out) + "\n"
