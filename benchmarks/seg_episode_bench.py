"""The tracked peg point against its true projection in whole episodes, HSV vs U-Net
segmentation, with every light's intensity scaled (issue 15's episode criterion).

    MUJOCO_GL=egl .venv/bin/python benchmarks/seg_episode_bench.py [--tasks cylinder,...]
        [--lights 0.5,1.0,1.6] [--segmenters hsv,unet] [--trial 1] [--json out.json]

Per episode (the task's scene lights x the factor, ``perception.segmenter`` set): the
success, and at every controller tick the distance [px] between the peg point the loop
servoes on (the tracker's ``y_peg``, per view) and the true projection of the peg's 3D
point (the world's ground truth, used for scoring only). Prints the median and p90 over
all ticks and both views. Instrumentation: the servo's ``tick`` and the metrics'
``score`` are wrapped in this process to read both values; the loop is unchanged.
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

from qpservo.control.servo import StereoServo  # noqa: E402
from qpservo.errors import QPServoError  # noqa: E402
from qpservo.run.metrics import EpisodeMetrics  # noqa: E402
from qpservo.run.runner import EpisodeOptions, run_episode  # noqa: E402
from qpservo.task.spec import Task  # noqa: E402


class _Probe:
    """Pairs each tick's measured peg point with the truth scored on the same tick."""

    def __init__(self) -> None:
        self.last_y: dict | None = None
        self.dist: list[float] = []

    def install(self) -> None:
        tick, score = StereoServo.tick, EpisodeMetrics.score
        probe = self

        def tick_probe(servo, q, y_peg, *a, **k):
            probe.last_y = {s: np.asarray(v, float)[:2] for s, v in y_peg.items()}
            return tick(servo, q, y_peg, *a, **k)

        def score_probe(metrics, truth, *a, **k):
            if truth is not None and probe.last_y is not None:
                for s, y in probe.last_y.items():
                    probe.dist.append(float(np.hypot(*(y - truth.peg_px[s][:2]))))
            return score(metrics, truth, *a, **k)

        StereoServo.tick, EpisodeMetrics.score = tick_probe, score_probe  # type: ignore[method-assign, assignment]


def episode(task_name: str, light: float, segmenter: str, trial: int, probe: _Probe) -> dict:
    t = Task.from_yaml(ROOT / "tasks" / f"{task_name}.yaml")
    lights = [L.model_copy(update={"intensity": L.intensity * light}) for L in t.scene.lights]
    t = t.model_copy(
        update={
            "scene": t.scene.model_copy(update={"lights": lights}),
            "perception": t.perception.model_copy(update={"segmenter": segmenter}),
        }
    )
    probe.dist, probe.last_y = [], None
    opts = EpisodeOptions(seed=0, trial=trial, video=False, progress=False, plots=False)
    try:
        r = run_episode(t, out_dir=None, options=opts)
    except (QPServoError, ValueError, RuntimeError) as exc:  # e.g. the selector fails
        r = {"success": False, "status": f"error: {exc}", "ticks": 0}
    d = np.array(probe.dist)
    return {
        "task": task_name,
        "light": light,
        "segmenter": segmenter,
        "success": r.get("success"),
        "status": r.get("status"),
        "stop_reason": r.get("stop_reason"),
        "ticks": r.get("ticks"),
        "track_px_median": float(np.median(d)) if len(d) else None,
        "track_px_p90": float(np.percentile(d, 90)) if len(d) else None,
        "sse_px": r.get("sse_px"),
        "true_sse_px": r.get("true_sse_px"),
        "wall_time_s": r.get("wall_time_s"),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", default="cylinder,square,hexagon")
    ap.add_argument("--lights", default="0.5,1.0,1.6")
    ap.add_argument("--segmenters", default="hsv,unet")
    ap.add_argument("--trial", type=int, default=1)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    probe = _Probe()
    probe.install()
    rows = []
    print(f"{'task':<9} {'light':>5} {'seg':<5} {'ok':>3} {'ticks':>5}  tracked peg - truth [px]")
    for name in args.tasks.split(","):
        for light in (float(x) for x in args.lights.split(",")):
            for seg in args.segmenters.split(","):
                r = episode(name, light, seg, args.trial, probe)
                rows.append(r)
                med, p90 = r["track_px_median"], r["track_px_p90"]
                cell = "-" if med is None else f"median {med:.2f}  p90 {p90:.2f}"
                ok = "yes" if r["success"] else "no"
                line = f"{name:<9} {light:>5} {seg:<5} {ok:>3} {r['ticks']:>5}  {cell}"
                if str(r["status"]).startswith("error"):
                    line += f"  ({r['status']})"
                elif not r["success"] and r.get("stop_reason"):
                    line += f"  ({r['stop_reason']})"
                print(line, flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
