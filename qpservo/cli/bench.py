"""``qpservo bench``: the paper's tables (every pair x trial x rep, both controllers),
across lightings, on a process pool or Ray."""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import as_completed
from pathlib import Path
from typing import Any

from qpservo.cli.port import add_lighting_options
from qpservo.cli.run import _episode_options


def add_commands(sub: argparse._SubParsersAction) -> None:
    bench = _add_bench(sub)
    add_lighting_options(bench)
    bench.add_argument("--out", default="runs/bench")
    bench.set_defaults(func=_cmd_bench)


def _add_bench(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    bench = sub.add_parser("bench", help="every pair x trial x rep, adaptive and calibrated")
    bench.add_argument(
        "tasks",
        nargs="*",
        default=None,
        help="task files (default: tasks/cylinder.yaml square.yaml hexagon.yaml)",
    )
    _episode_options(bench)
    bench.add_argument("--trials", type=int, default=3)
    bench.add_argument("--reps", type=int, default=10)
    bench.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    bench.add_argument(
        "--executor",
        choices=("pool", "ray"),
        default="pool",
        help="pool: local processes (default); ray: one Ray task per episode "
        "(pip install 'qpservo[cluster]', docs/cluster.md)",
    )
    bench.add_argument(
        "--address",
        default=None,
        help="--executor ray: a running cluster (auto or HOST:PORT); default: a local Ray "
        "with --workers CPUs",
    )
    bench.add_argument(
        "--controllers",
        default="adaptive,calibrated",
        help="comma-separated list (adaptive, calibrated)",
    )
    return bench


def _run_job(job_dict: dict) -> dict:
    """Worker entry: one episode in its own process; never raises."""
    from qpservo.run.runner import EpisodeOptions, run_episode_file

    opts = EpisodeOptions(**job_dict.pop("options"))
    try:
        return run_episode_file(job_dict["task_path"], out_dir=job_dict["out_dir"], options=opts)
    except Exception as exc:  # the episode's own report already records a crash
        return {
            "success": False,
            "status": "crashed",
            "stop_reason": f"{type(exc).__name__}: {exc}",
        }


def _episode_transcript(transcript: str | None, job) -> str | None:
    """A bench recorded with --record holds one transcript per episode folder."""
    if transcript is None or not Path(transcript).is_dir():
        return transcript
    return str(Path(transcript) / "episodes" / Path(job.out_dir).name / "transcript.json")


def _cmd_bench(args: argparse.Namespace) -> int:
    from qpservo.run.bench import aggregate, markdown_tables, plan_jobs

    paths = args.tasks or [f"tasks/{n}.yaml" for n in ("cylinder", "square", "hexagon")]
    for p in paths:
        if not Path(p).is_file():
            print(f"qpservo bench: no task file {p!r}", file=sys.stderr)
            return 2
    from qpservo.task.eye_in_hand import task_mode

    modes = {task_mode(p) for p in paths}
    if "eye_in_hand" in modes:
        if len(modes) > 1:
            print("qpservo bench: eye-in-hand and stereo tasks in one bench", file=sys.stderr)
            return 2
        from qpservo.cli.port import cmd_bench_port

        return cmd_bench_port(args, paths)
    if args.chains is not None:
        print(
            "qpservo bench: --chains is for eye-in-hand tasks; a peg-in-hole bench compares "
            "segmenters (--segmenters hsv,unet) under --lighting",
            file=sys.stderr,
        )
        return 2
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    if args.lighting is not None:
        return _cmd_bench_lighting(args, paths, controllers)
    jobs = plan_jobs(
        [(Path(p).stem, p) for p in paths],
        trials=args.trials,
        reps=args.reps,
        controllers=controllers,
        selector=args.selector or "geometric",
        out_dir=args.out,
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    from qpservo.run.safety import Terminated, terminate_on_signals

    try:
        with terminate_on_signals():
            results = _run_jobs(jobs, args, out)
    except (KeyboardInterrupt, Terminated) as exc:
        stopped = "interrupted" if isinstance(exc, KeyboardInterrupt) else str(exc)
        print(f"\nbench {stopped}; the episodes finished so far are in {out}", file=sys.stderr)
        return 130 if isinstance(exc, KeyboardInterrupt) else exc.exit_code
    wall = time.perf_counter() - t0
    print(markdown_tables(aggregate(results)))
    print(
        f"{len(jobs)} episodes in {wall / 60:.1f} min with {args.workers} workers "
        f"({args.executor}); "
        f"written {out}/bench.json, bench.md, episodes.json"
    )
    return 0


def _cmd_bench_lighting(args: argparse.Namespace, paths: list[str], controllers) -> int:
    """Peg-in-hole tasks x lighting regime x segmenter (``qpservo.run.bench_lighting``)."""
    from qpservo.run.bench_lighting import (
        aggregate_stereo_lighting,
        markdown_stereo_lighting,
        parse_segmenters,
        plan_lighting_jobs,
    )
    from qpservo.run.port_lighting_bench import parse_lighting
    from qpservo.task.spec import TaskError

    try:
        regimes = parse_lighting(args.lighting) or []
        segs = parse_segmenters(args.segmenters)
        jobs = plan_lighting_jobs(
            paths, regimes, segs, trials=args.trials, reps=args.reps,
            controllers=controllers, selector=args.selector or "geometric", out_dir=args.out,
        )  # fmt: skip
    except (ValueError, TaskError) as exc:
        print(f"qpservo bench: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = _run_jobs(jobs, args, out, save=_save_lighting_bench)
    print(markdown_stereo_lighting(aggregate_stereo_lighting(results)))
    print(
        f"{len(jobs)} episodes in {(time.perf_counter() - t0) / 60:.1f} min with "
        f"{args.workers} workers; written {out}/bench.json, bench.md, episodes.json"
    )
    return 0


def _save_lighting_bench(out: Path, results: list[tuple[Any, dict]]) -> None:
    """The lighting bench's bench.json (rows per pair x regime x segmenter x controller),
    episodes.json and bench.md of the episodes finished so far."""
    from qpservo.run.bench import job_dict
    from qpservo.run.bench_lighting import aggregate_stereo_lighting, markdown_stereo_lighting
    from qpservo.run.report import write_json_atomic

    rows = aggregate_stereo_lighting(results)
    write_json_atomic(out / "bench.json", rows)
    write_json_atomic(
        out / "episodes.json", [{"job": job_dict(j), "report": r} for j, r in results]
    )
    (out / "bench.md").write_text(markdown_stereo_lighting(rows), encoding="utf-8")


def _save_bench(out: Path, results: list[tuple[Any, dict]]) -> None:
    """bench.json, episodes.json and bench.md of the episodes finished so far."""
    from qpservo.run.bench import aggregate, job_dict, markdown_tables
    from qpservo.run.report import write_json_atomic

    rows = aggregate(results)
    write_json_atomic(out / "bench.json", rows)
    write_json_atomic(
        out / "episodes.json", [{"job": job_dict(j), "report": r} for j, r in results]
    )
    (out / "bench.md").write_text(markdown_tables(rows), encoding="utf-8")


def _job_options(job: Any, args: argparse.Namespace) -> dict[str, Any]:
    """The episode options of one bench job (what a worker process receives)."""
    return dict(
        seed=job.seed,
        trial=job.trial,
        selector=args.selector,
        transcript=_episode_transcript(args.transcript, job),
        controller=job.controller,
        world=args.world,
        image_size=args.image_size,
        video=False,
        progress=False,
        record=args.record,
    )


def _run_jobs(
    jobs: list[Any], args: argparse.Namespace, out: Path, *, save: Any = None
) -> list[tuple[Any, dict]]:
    """Every job in a process pool, results saved as they finish (``save(out, results)``,
    default :func:`_save_bench`; a progress bar)."""
    save = save or _save_bench
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from qpservo.run.bench import job_dict
    from qpservo.run.ray_pool import outcome

    results: list[tuple[Any, dict]] = []
    columns = ("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn())
    with (
        Progress(*columns, TimeElapsedColumn()) as bar,
        _executor(args) as pool,
    ):
        task_id = bar.add_task("episodes", total=len(jobs))
        futures = {}
        for job in jobs:
            d = job_dict(job)
            d["options"] = _job_options(job, args)
            futures[pool.submit(_run_job, d)] = job
        for fut in as_completed(futures):
            job = futures[fut]
            results.append((job, outcome(fut)))
            ok = sum(bool(r.get("success")) for _, r in results)
            bar.update(task_id, advance=1, description=f"episodes ({ok} ok)")
            save(out, results)
    return results


def _executor(args: argparse.Namespace) -> Any:
    """The bench's executor: the local process pool, or Ray (``--executor ray``)."""
    if getattr(args, "executor", "pool") == "ray":
        from qpservo.run.ray_pool import ray_episode_pool

        return ray_episode_pool(address=args.address, num_cpus=args.workers)
    from qpservo.run.pool import episode_pool

    return episode_pool(args.workers)
