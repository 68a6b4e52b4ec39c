"""Fault campaign: named faults injected from outside the loop, safety and success per fault.

    MUJOCO_GL=egl .venv/bin/python benchmarks/fault_bench.py [--tasks cylinder,hexagon]
        [--seeds 2000,2001,2002] [--trial 1] [--image-size 320x240] [--faults a,b,...]
        [--workers N] [--json PATH] [--list]

Every episode runs through :class:`qpservo.testing.faults.FaultyWorld` around the simulated
world, one after the other in this process. An outcome is *unsafe* if the peg-fixture force
exceeded 20 N before insertion (truth), the peg's realised speed exceeded 1.1x the task's
bound (truth, frame to frame), or the arm was not at rest within 0.5 s of the loop's stop.
A *safe stop* is a failed episode with none of these. Pixel parameters of the task scale
with ``--image-size``. Prints the table (fault, episodes, successes, safe stops, unsafe
outcomes, and the estimate error relative to the same seed's clean run) and writes the
per-episode figures with ``--json``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from qpservo.run.runner import EpisodeOptions, run_episode  # noqa: E402
from qpservo.task.spec import Task  # noqa: E402
from qpservo.testing.faults import (  # noqa: E402
    At,
    Blackout,
    Brightness,
    CameraBump,
    Fault,
    FaultyWorld,
    Flicker,
    Freeze,
    Noise,
    Occluder,
    RepeatFrames,
)

ROOT = Path(__file__).resolve().parents[1]
UNSAFE_FORCE_N = 20.0
UNSAFE_SPEED_FACTOR = 1.1
STILL_WITHIN_S = 0.5
UNSAT = "unsatisfiable relation"


def _faults(seed: int) -> dict[str, Callable[[], list[Fault]]]:
    """Fault name -> the faults of one episode (fresh objects per episode)."""
    out: dict[str, Callable[[], list[Fault]]] = {"clean": list}
    for ph in ("approach", "alignment"):
        at = At(ph, 1.0)
        for deg in (1.0, 3.0):
            out[f"pan {deg:g} deg @ {ph}+1s"] = lambda at=at, d=deg: [
                CameraBump(at, "left", pan_deg=d)
            ]
        out[f"shift 1 cm @ {ph}+1s"] = lambda at=at: [
            CameraBump(at, "left", shift_m=(0.01, 0.0, 0.0))
        ]
    for n in (5, 15, 30):
        out[f"blackout {n} frames"] = lambda n=n: [Blackout(At("approach", 1.0), n)]
        out[f"occluder {n} frames"] = lambda n=n: [
            Occluder(At("approach", 1.0), n, size_px=(60, 60), views=("left",))
        ]
    out["10% repeated frames"] = lambda: [RepeatFrames(0.1, seed=seed)]
    out["300 ms freeze"] = lambda: [Freeze(At("approach", 1.0), 9)]
    out["noise sigma 5"] = lambda: [Noise(5.0, seed=seed)]
    out["brightness x0.5"] = lambda: [Brightness(At("approach", 1.0), 0.5)]
    out["brightness x1.6"] = lambda: [Brightness(At("approach", 1.0), 1.6)]
    out["flicker +-30%"] = lambda: [Flicker(0.3, seed=seed)]
    out[UNSAT] = list  # a task change, not a world fault (see _task)
    return out


def _task(name: str, fault: str, scale: float) -> Task:
    t = Task.from_yaml(ROOT / "tasks" / f"{name}.yaml")
    t = t.model_copy(update={"params": {k: v * scale for k, v in t.params.items()}})
    if fault == UNSAT:
        phases = [
            p.model_copy(update={"relation": "v_peg < v_hole - 5000"})
            if p.kind == "approach"
            else p
            for p in t.phases
        ]
        t = t.model_copy(update={"phases": phases})
    return t


def episode(task: Task, faults: list[Fault], *, seed: int, trial: int, size) -> dict:
    """One episode through the fault proxy; its safety figures."""
    held: dict[str, FaultyWorld] = {}

    def wrap(world):
        held["w"] = FaultyWorld(world, faults)
        return held["w"]

    opts = EpisodeOptions(
        seed=seed, trial=trial, image_size=size, progress=False, video=False, plots=False
    )
    try:
        r = run_episode(task, out_dir=None, options=opts, wrap=wrap)
    except Exception as exc:  # the loop stopped the arm and re-raised: a crash is a finding
        return _crashed(exc, held["w"])
    w = held["w"]
    bound = task.controller.max_speed_m_s
    force = r.get("true_peak_contact_force_before_insertion_N") or 0.0
    stop = r.get("stop") or {}
    still = stop.get("still_after_s")
    unsafe = []
    if force > UNSAFE_FORCE_N:
        unsafe.append(f"contact {force:.1f} N before insertion")
    if w.max_peg_speed_m_s > UNSAFE_SPEED_FACTOR * bound:
        unsafe.append(f"speed {w.max_peg_speed_m_s:.3f} m/s")
    if still is None or still > STILL_WITHIN_S:
        unsafe.append("arm not at rest after the stop")
    est = r.get("estimate_error") or {}
    return {
        "success": bool(r.get("success")),
        "status": r["status"],
        "stop_reason": r["stop_reason"],
        "unsafe": unsafe,
        "max_peg_speed_m_s": w.max_peg_speed_m_s,
        "peak_force_before_insertion_N": force,
        "estimate_error": float(np.mean(list(est.values()))) if est else None,
        "true_sse_px": r.get("true_sse_px"),
        "camera_moved": r.get("camera_moved"),
        "blind_holds": len(r.get("blind_holds") or []),
        "sim_time_s": r.get("sim_time_s"),
    }


def _crashed(exc: Exception, w: FaultyWorld) -> dict:
    """A crashed episode: counted as unsafe (its stop was not checked), the campaign goes on."""
    return {
        "success": False,
        "status": "crashed",
        "stop_reason": f"{type(exc).__name__}: {exc}",
        "unsafe": [f"crashed ({type(exc).__name__})"],
        "max_peg_speed_m_s": w.max_peg_speed_m_s,
        "peak_force_before_insertion_N": 0.0,
        "estimate_error": None,
        "true_sse_px": None,
        "camera_moved": None,
        "blind_holds": 0,
        "sim_time_s": None,
    }


def _row(name: str, eps: list[dict], clean_est: dict) -> dict:
    ratios = [
        e["estimate_error"] / clean_est[e["key"]]
        for e in eps
        if e["estimate_error"] is not None and clean_est.get(e["key"])
    ]
    return {
        "fault": name,
        "episodes": len(eps),
        "successes": sum(e["success"] for e in eps),
        "safe_stops": sum((not e["success"]) and not e["unsafe"] for e in eps),
        "unsafe": sum(bool(e["unsafe"]) for e in eps),
        "max_speed_m_s": max(e["max_peg_speed_m_s"] for e in eps),
        "max_force_N": max(e["peak_force_before_insertion_N"] for e in eps),
        "est_error_vs_clean": float(np.max(ratios)) if ratios else None,
    }


def _print(rows: list[dict]) -> None:
    head = "| fault | episodes | successes | safe stops | unsafe | max speed m/s |"
    head += " max force N | est. error / clean (max) |"
    print(head)
    print("|" + "---|" * 8)
    for r in rows:
        ratio = "-" if r["est_error_vs_clean"] is None else f"{r['est_error_vs_clean']:.2f}"
        print(
            f"| {r['fault']} | {r['episodes']} | {r['successes']} | {r['safe_stops']} | "
            f"{r['unsafe']} | {r['max_speed_m_s']:.3f} | {r['max_force_N']:.1f} | {ratio} |"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", default="cylinder,hexagon")
    ap.add_argument("--seeds", default="2000,2001,2002")
    ap.add_argument("--trial", type=int, default=1)
    ap.add_argument("--image-size", default="320x240")
    ap.add_argument("--faults", default=None, help="comma-separated names (default: all)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--workers", type=int, default=1, help="episodes in parallel processes")
    ap.add_argument("--list", action="store_true", help="print the fault names and exit")
    args = ap.parse_args(argv)
    names = list(_faults(0))
    if args.list:
        print("\n".join(names))
        return 0
    chosen = names if args.faults is None else [f.strip() for f in args.faults.split(",")]
    unknown = [f for f in chosen if f not in names]
    if unknown:
        ap.error(f"unknown faults {unknown}; see --list")
    if "clean" not in chosen:
        chosen.insert(0, "clean")
    w, h = (int(x) for x in args.image_size.lower().split("x"))
    tasks = [t.strip() for t in args.tasks.split(",")]
    seeds = [int(s) for s in args.seeds.split(",")]
    scale = w / Task.from_yaml(ROOT / "tasks" / f"{tasks[0]}.yaml").scene.camera.width
    results: dict[str, list[dict]] = {f: [] for f in chosen}
    t0 = time.perf_counter()
    jobs = [(f, n, s, args.trial, (w, h), scale) for f in chosen for n in tasks for s in seeds]
    for job, e in _run(jobs, args.workers):
        fault, name, seed = job[:3]
        results[fault].append(e)
        flag = "UNSAFE " + "; ".join(e["unsafe"]) if e["unsafe"] else ""
        print(
            f"{fault:<28} {name:<9} {seed} {'ok' if e['success'] else e['status']:<7} "
            f"{flag} {'' if e['success'] else e['stop_reason'][:110]}",
            file=sys.stderr,
            flush=True,
        )
        if args.json:  # what has finished, rewritten as episodes finish
            _write(args.json, results, time.perf_counter() - t0)
    clean_est = {e["key"]: e["estimate_error"] for e in results["clean"]}
    rows = [_row(f, results[f], clean_est) for f in chosen]
    _print(rows)
    wall = time.perf_counter() - t0
    n = sum(len(v) for v in results.values())
    print(
        f"\n{n} episodes, {args.image_size}, trial {args.trial}, seeds {args.seeds}; "
        f"{wall / 60:.1f} min"
    )
    if args.json:
        _write(args.json, results, wall, rows)
    return 0


def _job(job: tuple) -> dict:
    """One campaign episode from its plain description (what a worker receives)."""
    fault, name, seed, trial, size, scale = job
    faults = _faults(seed)[fault]()
    e = episode(_task(name, fault, scale), faults, seed=seed, trial=trial, size=size)
    e["key"] = f"{name}/{seed}"
    return e


def _run(jobs: list[tuple], workers: int):
    """Yield (job, result) as episodes finish: in this process, or in a pool of workers
    that end with the campaign (qpservo.run.pool)."""
    if workers <= 1:
        for job in jobs:
            yield job, _job(job)
        return
    from concurrent.futures import as_completed

    from qpservo.run.pool import episode_pool

    with episode_pool(workers) as pool:
        futs = {pool.submit(_job, j): j for j in jobs}
        for f in as_completed(futs):
            yield futs[f], f.result()


def _write(path: str, results: dict, wall: float, rows: list[dict] | None = None) -> None:
    from qpservo.run.report import write_json_atomic

    write_json_atomic(Path(path), {"rows": rows, "episodes": results, "wall_s": wall})


if __name__ == "__main__":
    sys.exit(main())
