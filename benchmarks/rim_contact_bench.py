"""The rim at tight clearance with scripted true poses: the descent force of a peg driven
straight down at a given offset from the hole's axis (no vision, true kinematics).

    MUJOCO_GL=egl .venv/bin/python benchmarks/rim_contact_bench.py
        [--tasks tasks/cylinder_tight.yaml ...] [--offsets-mm 0.3,0.5] [--json PATH]

For each task, trial (1-3, no jitter), direction (+x, +y, -x, -y of the fixture) and offset:
hover 10 mm above the rim, descend 35 mm at 2 cm/s, release, score. Prints the peak
peg-fixture force of the descent (``max_descent_force_N``), the force before insertion,
the depth and the verdict, then per task and offset the smallest and largest force.
"""

from __future__ import annotations

import argparse
import json
import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from qpservo.model.kinematics import RobotModel  # noqa: E402
from qpservo.testing.scripted import goto_true_point  # noqa: E402
from sim.world import open_world  # noqa: E402

TASKS = ("tasks/cylinder_tight.yaml", "tasks/square_tight.yaml", "tasks/hexagon_tight.yaml")


def scripted(task: str, trial: int, direction_deg: float, off_mm: float) -> dict:
    w = open_world(task, seed=1, trial=trial, randomize=False)
    try:
        model = RobotModel.from_urdf(
            w.urdf_path, point_offset=tuple(map(float, w.true_peg_point_offset))
        )
        hole = w.truth().hole_point
        Rh = w.data.xmat[w.ids.fixture_body].reshape(3, 3)
        a = math.radians(direction_deg)
        off = Rh @ np.array([math.cos(a), math.sin(a), 0.0]) * off_mm * 1e-3
        goto_true_point(
            w, model, hole + off + [0, 0, 0.01], tol_m=5e-5, speed_m_s=0.05, timeout_s=10.0
        )
        goto_true_point(
            w, model, hole + off + [0, 0, -0.035], tol_m=1e-4, speed_m_s=0.02, timeout_s=3.0
        )
        depth = w.truth().insertion_depth_m
        w.release()
        rep = w.success()
    finally:
        w.close()
    return {
        "task": task,
        "trial": trial,
        "direction_deg": direction_deg,
        "off_mm": off_mm,
        "depth_mm": 1e3 * depth,
        "max_descent_force_N": rep.max_descent_force_N,
        "max_force_before_insertion_N": rep.max_force_before_insertion_N,
        "success": rep.success,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS))
    ap.add_argument("--offsets-mm", default="0.0,0.3,0.5")
    ap.add_argument("--json", default=None, metavar="PATH")
    args = ap.parse_args(argv)
    offsets = [float(x) for x in args.offsets_mm.split(",")]
    load0 = os.getloadavg()[0]
    rows = []
    print(f"{'task':28} {'trial':>5} {'dir':>4} {'off mm':>6} {'depth mm':>8} {'F descent N':>11} "
          f"{'F before N':>10} success")  # fmt: skip
    for task in args.tasks:
        for off in offsets:
            for trial in (1, 2, 3):
                for direction in (0.0, 90.0, 180.0, 270.0):
                    r = scripted(task, trial, direction, off)
                    rows.append(r)
                    print(
                        f"{task:28} {trial:>5} {direction:4.0f} {off:6.2f} {r['depth_mm']:8.1f} "
                        f"{r['max_descent_force_N']:11.1f} "
                        f"{r['max_force_before_insertion_N']:10.1f} {r['success']}",
                        flush=True,
                    )
    print("\nper task and offset: successes, descent force min / max [N]")
    summary = []
    for task in args.tasks:
        for off in offsets:
            sel = [r for r in rows if r["task"] == task and r["off_mm"] == off]
            f = [r["max_descent_force_N"] for r in sel]
            ok = sum(r["success"] for r in sel)
            summary.append({"task": task, "off_mm": off, "successes": ok, "runs": len(sel),
                            "force_min_N": min(f), "force_max_N": max(f)})  # fmt: skip
            print(f"  {task:28} off {off:.2f} mm: {ok}/{len(sel)} ok, {min(f):.1f} / {max(f):.1f}")
    print(f"load average {load0:.1f} at start, {os.getloadavg()[0]:.1f} at end")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"rows": rows, "summary": summary}, fh, indent=2)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
