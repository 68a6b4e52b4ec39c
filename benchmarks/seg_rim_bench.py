"""The peg point from HSV and from the U-Net at the start pose and just above the rim.

    MUJOCO_GL=egl .venv/bin/python benchmarks/seg_rim_bench.py [--lights 0.5,1.0,1.6]
        [--hovers start,5,10,30,100] [--json out.json]

For the three peg/hole pairs, trials 1-3 at seed 0, both views: the start frame and the
peg moved by IK to ``hover`` px above the hole point (``qpservo.testing.rim_views``),
every light scaled. The peg point is measured as the tracker re-anchors it
(``measure_semantic`` with the start frame's rim and plane, on the learned masks for
``unet``) and compared with the true projection of the peg's 3D point. Prints per
segmenter and light how many views have no peg point, how many are > 2 px off, and the
median / p90 distance [px] of the others.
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

from qpservo.perception.measure import measure_semantic  # noqa: E402
from qpservo.perception.points import SemanticError  # noqa: E402
from qpservo.perception.segmentation import (  # noqa: E402
    SegmentationError,
    learned_masks,
    segment_object,
)
from qpservo.perception.tracking import start_plane  # noqa: E402
from qpservo.task.spec import Task  # noqa: E402

PAIRS = ("cylinder", "square", "hexagon")
VIEWS = ("left", "right")


def _views(pair: str, trial: int, hover: float | None, light: float):
    """(images, start images, true peg points), or None where the IK cannot reach."""
    import sim.world as sw
    from qpservo.testing.rim_views import rim_view

    task = Task.from_yaml(ROOT / "tasks" / f"{pair}.yaml")
    with sw.open_world(task, seed=0, trial=trial) as w:
        if hover is None:
            w.model.light_diffuse[:] = w.model.light_diffuse * light
            images = dict(zip(VIEWS, w.capture(), strict=True))
            return images, images, dict(w.truth().peg_px)
        try:
            rv = rim_view(w, light=light, seed=0, hover_px=hover)
        except RuntimeError:  # IK did not converge
            return None
        return rv.images, rv.start_images, rv.peg_px


def peg_error(task: Task, images: dict, start: dict, truth: dict, view: str) -> float:
    """Distance [px] of the re-anchored peg point from its truth (inf: none)."""
    st = task.perception
    raw_start, raw_now = learned_masks(start[view], st), learned_masks(images[view], st)
    try:
        hole = segment_object(start[view], "hole", st, raw=(raw_start or {}).get("hole"))
        rim = hole.inner[0] if hole.inner else None
        plane = start_plane(task, start[view], rim, hole.outer, raw=raw_start)
        p = measure_semantic(images[view], "peg", task, plane=plane, rim=rim, raw=raw_now)
    except (SegmentationError, SemanticError):
        return float("inf")
    return float(np.hypot(*(p - truth[view])))


def sweep(lights: list[float], hovers: list[float | None]) -> list[dict]:
    rows = []
    for pair in PAIRS:
        base = Task.from_yaml(ROOT / "tasks" / f"{pair}.yaml")
        for trial in (1, 2, 3):
            for hover in hovers:
                for light in lights:
                    got = _views(pair, trial, hover, light)
                    if got is None:
                        continue
                    for seg in ("hsv", "unet"):
                        st = base.perception.model_copy(update={"segmenter": seg})
                        task = base.model_copy(update={"perception": st})
                        for v in VIEWS:
                            images, start, truth = got
                            e = peg_error(task, images, start, truth, v)
                            rows.append(
                                {"pair": pair, "trial": trial, "hover": hover, "light": light}
                                | {"view": v, "segmenter": seg, "peg_px": e}
                            )
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lights", default="0.5,1.0,1.6")
    ap.add_argument("--hovers", default="start,5,10,30,100", help="'start' or px above")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    lights = [float(x) for x in args.lights.split(",")]
    hovers = [None if h == "start" else float(h) for h in args.hovers.split(",")]
    rows = sweep(lights, hovers)
    print(f"{'segmenter@light':<16} {'n':>4} {'none':>5} {'>2px':>5}  median / p90 [px]")
    summary = {}
    for seg in ("hsv", "unet"):
        for light in lights:
            sel = [r for r in rows if r["segmenter"] == seg and r["light"] == light]
            e = np.array([r["peg_px"] for r in sel])
            ok = e[np.isfinite(e)]
            cell = {
                "n": len(e),
                "none": int(np.isinf(e).sum()),
                "over_2px": int((ok > 2).sum()),
                "median_px": float(np.median(ok)) if len(ok) else None,
                "p90_px": float(np.percentile(ok, 90)) if len(ok) else None,
            }
            summary[f"{seg}@{light}"] = cell
            med = "-" if cell["median_px"] is None else f"{cell['median_px']:.3f}"
            p90 = "-" if cell["p90_px"] is None else f"{cell['p90_px']:.2f}"
            print(
                f"{seg + '@' + str(light):<16} {cell['n']:>4} {cell['none']:>5} "
                f"{cell['over_2px']:>5}  {med} / {p90}"
            )
    if args.json:
        Path(args.json).write_text(json.dumps({"summary": summary, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
