"""The identification motion: camera-estimate error with and without it, per episode.

    MUJOCO_GL=egl .venv/bin/python benchmarks/identification_bench.py \\
        [--tasks cylinder,square,hexagon] [--seeds 0,1] [--trial 1|random] \\
        [--duration 4.0] [--amplitude 0.02] [--image-size 640x480] [--workers 2] [--json PATH]

Each (task, seed) runs twice in the MuJoCo world from the same rough guess (30 % / 15 deg /
10 cm off): without the motion and with ``controller.identification``. Prints per episode
the estimate's relative error (mean of the two cameras) at the start, after the motion, at
the end of approach and at the end, success, the true SSE and the sim time; then the
medians. The kinematic counterpart is benchmarks/servo_bench.py ("+ 2 s excitation").
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from concurrent.futures import as_completed
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from qpservo.run.pool import episode_pool  # noqa: E402
from qpservo.run.report import write_json_atomic  # noqa: E402
from qpservo.run.runner import EpisodeOptions, run_episode  # noqa: E402
from qpservo.settings.controller import IdentificationSettings  # noqa: E402
from qpservo.task.spec import Task  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _mean(d: dict | None) -> float | None:
    return None if not d else float(sum(d.values()) / len(d))


def _phase_error(report: dict, name: str) -> float | None:
    for ph in report.get("phases") or []:
        if ph["name"] == name:
            return _mean(ph.get("estimate_error"))
    return None


def episode(job: tuple) -> dict:
    """One episode: (task name, seed, trial or None, (w, h), duration [s], amplitude [m])."""
    name, seed, trial, size, duration, amplitude = job
    task = Task.from_yaml(ROOT / "tasks" / f"{name}.yaml")
    scale = size[0] / task.scene.camera.width
    ident = IdentificationSettings(duration_s=duration, amplitude_m=amplitude)
    task = task.model_copy(
        update={
            "params": {k: v * scale for k, v in task.params.items()},
            "controller": task.controller.model_copy(update={"identification": ident}),
        }
    )
    opts = EpisodeOptions(
        seed=seed, trial=trial, image_size=size, progress=False, video=False, plots=False
    )
    r = run_episode(task, out_dir=None, options=opts)
    sse = r.get("true_sse_px") or {}
    return {
        "task": name,
        "seed": seed,
        "identification_s": duration,
        "success": bool(r.get("success")),
        "stop_reason": r["stop_reason"],
        "error_initial": _mean(r.get("estimate_error_initial")),
        "error_after_identification": _phase_error(r, "identification"),
        "error_end_of_approach": _phase_error(r, "approach"),
        "error_final": _mean(r.get("estimate_error")),
        "true_sse_px": max(sse.values()) if sse else None,
        "sim_time_s": r.get("sim_time_s"),
    }


def _fmt(x: float | None, f: str = ".3f") -> str:
    return "-" if x is None else format(x, f)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", default="cylinder,square,hexagon")
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--trial", default="1", help="1-based trial, or 'random' (trial=None)")
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--amplitude", type=float, default=0.02)
    ap.add_argument("--image-size", default="640x480")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    w, h = (int(x) for x in args.image_size.lower().split("x"))
    trial = None if args.trial == "random" else int(args.trial)
    jobs = [
        (name.strip(), int(seed), trial, (w, h), d, args.amplitude)
        for name in args.tasks.split(",")
        for seed in args.seeds.split(",")
        for d in (0.0, args.duration)
    ]
    t0 = time.perf_counter()
    rows: list[dict] = []
    with episode_pool(args.workers) as pool:
        futs = [pool.submit(episode, j) for j in jobs]
        for f in as_completed(futs):
            rows.append(f.result())
            e = rows[-1]
            print(
                f"{e['task']:<9} seed {e['seed']:<3} ident {e['identification_s']:g} s: "
                f"{'ok' if e['success'] else 'FAIL ' + e['stop_reason'][:80]}",
                file=sys.stderr,
                flush=True,
            )
    rows.sort(key=lambda e: (e["task"], e["seed"], e["identification_s"]))
    print(
        "| task | seed | motion s | success | M err initial | after motion | end of approach "
        "| final | true SSE max px | sim s |"
    )
    print("|" + "---|" * 10)
    for e in rows:
        print(
            f"| {e['task']} | {e['seed']} | {e['identification_s']:g} | {e['success']} | "
            f"{_fmt(e['error_initial'])} | {_fmt(e['error_after_identification'])} | "
            f"{_fmt(e['error_end_of_approach'])} | {_fmt(e['error_final'])} | "
            f"{_fmt(e['true_sse_px'], '.2f')} | {_fmt(e['sim_time_s'], '.1f')} |"
        )
    summary = {}
    for d in (0.0, args.duration):
        sel = [e for e in rows if e["identification_s"] == d]
        app = [e["error_end_of_approach"] for e in sel if e["error_end_of_approach"] is not None]
        summary[f"{d:g}"] = {
            "episodes": len(sel),
            "successes": sum(e["success"] for e in sel),
            "median_error_end_of_approach": statistics.median(app) if app else None,
            "max_error_end_of_approach": max(app) if app else None,
        }
        s = summary[f"{d:g}"]
        print(
            f"motion {d:g} s: {s['successes']}/{s['episodes']} successes; estimate error at "
            f"the end of approach median {_fmt(s['median_error_end_of_approach'])}, "
            f"max {_fmt(s['max_error_end_of_approach'])}"
        )
    wall = time.perf_counter() - t0
    print(f"{len(rows)} episodes, {args.image_size}, trial {args.trial}; {wall / 60:.1f} min")
    if args.json:
        write_json_atomic(args.json, {"episodes": rows, "summary": summary, "wall_s": wall})
    return 0


if __name__ == "__main__":
    sys.exit(main())
