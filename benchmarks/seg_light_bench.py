"""Semantic peg / hole points under dimmed and brightened light, HSV vs U-Net segmentation.

    MUJOCO_GL=egl .venv/bin/python benchmarks/seg_light_bench.py [--seeds N] [--json out.json]

Static frames of the three peg/hole pairs (the paper's trials 1-3 and N random seeded
draws each), both views, with every light's intensity scaled by 0.5, 1.0 and 1.6: the
perception path (``observe``: segmentation, clean-up, sub-pixel contours, semantic points)
with ``perception.segmenter: hsv`` and with ``unet``; each point against the true
projection of its 3D point. Prints the median and p90 distance [px] per segmenter and
light, and how often the object was not found. Static frames, not the servo episode the
issue's criterion names (that one is still to do).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from qpservo.perception.observe import observe  # noqa: E402
from qpservo.perception.segmentation import SegmentationError  # noqa: E402
from qpservo.perception.semantic import HOLE_POINT, PEG_POINT  # noqa: E402
from qpservo.task.spec import Task  # noqa: E402

PAIRS = ("cylinder", "square", "hexagon")
LIGHTS = (0.5, 1.0, 1.6)
VIEWS = ("left", "right")


def with_segmenter(task: Task, name: str, model: str | None = None) -> Task:
    upd = {"segmenter": name, "unet_model": model}
    return task.model_copy(update={"perception": task.perception.model_copy(update=upd)})


def sweep(n_seeds: int, model: str | None = None) -> list[dict]:
    import sim.world as sw

    rows = []
    for pair in PAIRS:
        base_task = Task.from_yaml(ROOT / "tasks" / f"{pair}.yaml")
        tasks = {s: with_segmenter(base_task, s, model) for s in ("hsv", "unet")}
        draws = [(t, t) for t in (1, 2, 3)] + [(None, 500 + k) for k in range(n_seeds)]
        for trial, seed in draws:
            w = sw.open_world(base_task, seed=seed, trial=trial)
            truth = w.truth()
            base = w.model.light_diffuse.copy()
            for light in LIGHTS:
                w.model.light_diffuse[:] = base * light
                images = dict(zip(VIEWS, w.capture(), strict=True))
                for seg_name, task in tasks.items():
                    try:
                        obs = observe(task, images)
                    except SegmentationError:
                        obs = None
                    for v in VIEWS:
                        row = {
                            "pair": pair,
                            "seed": seed,
                            "light": light,
                            "view": v,
                            "segmenter": seg_name,
                        }
                        for o, key, true_px in (
                            ("peg", PEG_POINT, truth.peg_px[v]),
                            ("hole", HOLE_POINT, truth.hole_px[v]),
                        ):
                            p = None if obs is None else obs[v].semantic[o].get(key)
                            row[f"{o}_px"] = None if p is None else float(np.hypot(*(p - true_px)))
                        rows.append(row)
            w.close()
    return rows


def summarize(rows: list[dict]) -> dict:
    out: dict = {}
    for seg in ("hsv", "unet"):
        for light in LIGHTS:
            sel = [r for r in rows if r["segmenter"] == seg and r["light"] == light]
            cell = {"n": len(sel)}
            for o in ("peg", "hole"):
                d = np.array([r[f"{o}_px"] for r in sel if r[f"{o}_px"] is not None])
                cell[o] = {
                    "median_px": float(np.median(d)) if len(d) else None,
                    "p90_px": float(np.percentile(d, 90)) if len(d) else None,
                    "missing": len(sel) - len(d),
                }
            out[f"{seg}@{light}"] = cell
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="random draws per pair (+ trials 1-3)")
    ap.add_argument("--model", default=None, help="an .onnx instead of the shipped model")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    rows = sweep(args.seeds, args.model)
    summ = summarize(rows)
    print(f"{'segmenter@light':<16} {'n':>4}  peg median / p90 [px] (missing)   hole median / p90")
    for k, c in summ.items():
        cells = []
        for o in ("peg", "hole"):
            s = c[o]
            if s["median_px"] is None:
                cells.append(f"{'-':>14} ({s['missing']})")
            else:
                cells.append(f"{s['median_px']:6.2f} / {s['p90_px']:6.2f} ({s['missing']})")
        print(f"{k:<16} {c['n']:>4}  {cells[0]:<32} {cells[1]}")
    if args.json:
        Path(args.json).write_text(json.dumps({"summary": summ, "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
