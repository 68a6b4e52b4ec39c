"""``qpservo bench`` of eye-in-hand tasks: seeded episodes per task, one table.

Seeds are 0..reps-1 per task (the port pose on the panel and the start pose follow from
the seed). Each row: success rate, final pose error (mean / worst), convergence time,
largest overshoot, the alpha decision.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def _stat(reports: Sequence[dict], key: str) -> tuple[float | None, float | None]:
    vals = [
        float(r["final_pose_error"][key])
        for r in reports
        if r.get("final_pose_error") and r["final_pose_error"].get(key) is not None
    ]
    return (float(np.mean(vals)), float(np.max(vals))) if vals else (None, None)


def aggregate_port(results: Sequence[tuple[str, int, dict]]) -> list[dict]:
    """``results``: (task name, seed, report). One row per task."""
    rows = []
    for task in sorted({t for t, _, _ in results}):
        reps = [r for t, _, r in results if t == task]
        conv = [r["convergence_time_s"] for r in reps if r.get("convergence_time_s") is not None]
        over = [max(r["overshoot"].values()) for r in reps if r.get("overshoot")]
        rows.append(
            {
                "task": task,
                "episodes": len(reps),
                "success_rate": float(np.mean([bool(r.get("success")) for r in reps])),
                "failed_seeds": [s for t, s, r in results if t == task and not r.get("success")],
                "lateral_mm": _stat(reps, "lateral_mm"),
                "depth_mm": _stat(reps, "depth_mm"),
                "yaw_deg": _stat(reps, "yaw_deg"),
                "tilt_deg": _stat(reps, "tilt_deg"),
                "convergence_time_s": (
                    (float(np.median(conv)), float(np.max(conv))) if conv else (None, None)
                ),
                "overshoot_max": float(np.max(over)) if over else None,
                "alpha": sorted({str(r.get("alpha_observable")) for r in reps}),
                "crashed": sum(r.get("status") == "crashed" for r in reps),
            }
        )
    return rows


def _f(x, nd=2) -> str:
    return "–" if x is None else f"{x:.{nd}f}"


def markdown_port_table(rows: Sequence[dict]) -> str:
    out = [
        "| task | episodes | success | lateral mean / max [mm] | depth mean / max [mm] "
        "| yaw mean / max [deg] | tilt max [deg] | t_conv median / max [s] | overshoot max |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        yaw = r["yaw_deg"]
        yaw_s = "unobservable" if yaw[0] is None else f"{_f(yaw[0], 3)} / {_f(yaw[1], 3)}"
        ct = r["convergence_time_s"]
        out.append(
            f"| {r['task']} | {r['episodes']} | {100 * r['success_rate']:.0f}% "
            f"| {_f(r['lateral_mm'][0], 3)} / {_f(r['lateral_mm'][1], 3)} "
            f"| {_f(r['depth_mm'][0], 3)} / {_f(r['depth_mm'][1], 3)} | {yaw_s} "
            f"| {_f(r['tilt_deg'][1], 3)} | {_f(ct[0])} / {_f(ct[1])} "
            f"| {_f(None if r['overshoot_max'] is None else 100 * r['overshoot_max'], 1)}% |"
        )
    return "\n".join(out) + "\n"
