"""The peg's yaw relative to the opening from the images, against the sim's bodies.

    MUJOCO_GL=egl .venv/bin/python benchmarks/yaw_bench.py
        [--pairs square,hexagon] [--trials 1,2,3] [--turns-deg -2,-1,0,1,2]
        [--heights-mm 8,40] [--tight] [--json PATH]

For each pair, trial (seeded jitter, seed = trial), height of the peg point above the
hole point and turn of the tool about the vertical (from the start orientation, which
already carries the fixture's yaw jitter): a static stereo pair, the tracker's
bottom-face fit with the start frame's opening homography (``measure_semantic``), each
view's yaw and the fused one (``perception.yaw``) against the true relative yaw. Prints per
pair and height the per-view and fused |error| (median / max) and the finite-difference
slope of the fused yaw against the turn (1.0 = right sign and gain).
"""

from __future__ import annotations

import argparse
import json
import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from qpservo.perception.yaw import fuse_yaw  # noqa: E402
from qpservo.task.spec import Task  # noqa: E402
from qpservo.testing.yaw_views import measured_view_yaws, yaw_view  # noqa: E402
from sim.world import open_world  # noqa: E402


def _floats(s: str) -> list[float]:
    return [float(x) for x in s.split(",") if x]


def measure(task: Task, pair: str, trial: int, turn_deg: float, height_mm: float) -> dict:
    with open_world(task, seed=trial, trial=trial) as w:
        view = yaw_view(w, pair, turn_rad=math.radians(turn_deg), height_mm=height_mm)
    ys = measured_view_yaws(task, view)
    fused = fuse_yaw(ys, pair)
    deg = math.degrees
    return {
        "pair": pair,
        "trial": trial,
        "turn_deg": turn_deg,
        "height_mm": height_mm,
        "true_deg": deg(view.true_yaw_rad),
        "views_deg": {v: None if y is None else deg(y.yaw_rad) for v, y in ys.items()},
        "fused_deg": None if fused is None else deg(fused),
    }


def _stats(x: list[float]) -> str:
    if not x:
        return "      -      "
    a = np.abs(np.asarray(x))
    return f"{np.median(a):.2f} / {a.max():.2f}"


def summarise(rows: list[dict]) -> None:
    print("pair     height  n  fit  view |err| deg  fused |err| deg  slope (fused vs turn)")
    keys = sorted({(r["pair"], r["height_mm"]) for r in rows})
    for pair, h in keys:
        rs = [r for r in rows if r["pair"] == pair and r["height_mm"] == h]
        view_err = [y - r["true_deg"] for r in rs for y in r["views_deg"].values() if y is not None]
        fused = [r for r in rs if r["fused_deg"] is not None]
        fused_err = [r["fused_deg"] - r["true_deg"] for r in fused]
        slopes = []
        for t in sorted({r["trial"] for r in fused}):
            ft = [r for r in fused if r["trial"] == t]
            if len(ft) >= 2:
                turn = np.array([r["turn_deg"] for r in ft])
                slopes.append(np.polyfit(turn, [r["fused_deg"] for r in ft], 1)[0])
        n_fit = sum(y is not None for r in rs for y in r["views_deg"].values())
        slope = f"{np.mean(slopes):.3f} ({min(slopes):.3f}..{max(slopes):.3f})" if slopes else "-"
        print(
            f"{pair:8s} {h:5.0f}  {len(rs):2d} {n_fit:3d}/{2 * len(rs):<3d}"
            f"{_stats(view_err):>13s}  {_stats(fused_err):>15s}  {slope}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pairs", default="square,hexagon")
    ap.add_argument("--trials", default="1,2,3")
    ap.add_argument("--turns-deg", default="-2,-1,0,1,2")
    ap.add_argument("--heights-mm", default="8,40")
    ap.add_argument("--tight", action="store_true", help="the 0.5 mm tasks (*_tight.yaml)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    rows = []
    for pair in a.pairs.split(","):
        task = Task.from_yaml(f"tasks/{pair}{'_tight' if a.tight else ''}.yaml")
        for trial in (int(t) for t in a.trials.split(",")):
            for h in _floats(a.heights_mm):
                for turn in _floats(a.turns_deg):
                    rows.append(measure(task, pair, trial, turn, h))
    summarise(rows)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
