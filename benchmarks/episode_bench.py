"""Whole-loop figures: episodes of the full method in the simulated world.

One episode per task (trial 1, adaptive, geometric selector, no video) in this process:
controller tick median / p99 (estimation + law + QP), the loop's compute per tick
(+ perception and phases), render time, wall time per episode, real-time factor with
rendering, and where the wall time goes (render, perception, controller, physics).

    .venv/bin/python benchmarks/episode_bench.py [TASKS...] [--seed 0] [--size 640x480]
                                                 [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from qpservo.run.runner import EpisodeOptions, run_episode_file  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "tasks",
        nargs="*",
        default=[str(ROOT / f"tasks/{n}.yaml") for n in ("cylinder", "square", "hexagon")],
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--trial", type=int, default=1)
    ap.add_argument("--controller", default="adaptive", choices=("adaptive", "calibrated"))
    ap.add_argument("--size", default=None, help="WxH (default: the task's 640x480)")
    ap.add_argument("--json", default=None, help="write the figures here")
    args = ap.parse_args()
    size = tuple(int(x) for x in args.size.split("x")) if args.size else None
    rows = []
    for path in args.tasks:
        opts = EpisodeOptions(
            seed=args.seed,
            trial=args.trial,
            controller=args.controller,
            image_size=size,
            video=False,
            progress=False,
            plots=False,
        )
        r = run_episode_file(path, out_dir=None, options=opts)
        split = r.get("time_split_s") or {}
        rows.append(
            {
                "task": Path(path).stem,
                "success": r.get("success"),
                "status": r.get("status"),
                "ticks": r.get("ticks"),
                "tick_ms_median": r["tick_ms"]["median"],
                "tick_ms_p99": r["tick_ms"]["p99"],
                "loop_ms_median": r["loop_ms"]["median"],
                "qp_ms_median": r["qp_ms"]["median"],
                "perception_ms_median": r["perception_ms"]["median"],
                "render_ms_median": r["render_ms"],
                "sim_time_s": r["sim_time_s"],
                "wall_time_s": r["wall_time_s"],
                "rtf": r["sim_time_s"] / r["wall_time_s"],
                "split_s": split,
            }
        )
    hdr = (
        f"{'task':<9} {'ok':>3} {'ticks':>5} {'tick ms':>15} {'loop ms':>8} {'qp ms':>6} "
        f"{'percep ms':>9} {'render ms':>9} {'sim s':>6} {'wall s':>6} {'RTF':>5}  "
        "wall split: render / perception / controller / physics / other [s]"
    )
    print(hdr)
    for x in rows:
        sp = x["split_s"]
        other = x["wall_time_s"] - sum(sp.values())
        print(
            f"{x['task']:<9} {'yes' if x['success'] else 'no':>3} {x['ticks']:>5} "
            f"{x['tick_ms_median']:>6.3f} / {x['tick_ms_p99']:>6.3f} {x['loop_ms_median']:>8.2f} "
            f"{x['qp_ms_median']:>6.3f} {x['perception_ms_median']:>9.2f} "
            f"{x['render_ms_median']:>9.1f} {x['sim_time_s']:>6.1f} {x['wall_time_s']:>6.1f} "
            f"{x['rtf']:>5.2f}  {sp.get('render', 0):.1f} / {sp.get('perception', 0):.1f} / "
            f"{sp.get('controller', 0):.1f} / {sp.get('physics', 0):.1f} / {other:.1f}"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
