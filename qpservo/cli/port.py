"""``qpservo run`` / ``qpservo bench`` for eye-in-hand tasks (``mode: eye_in_hand``);
``qpservo.cli.run`` dispatches here by the task file's mode."""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path


def _world(args: argparse.Namespace) -> str:
    return "sim_port" if args.world == "sim" else args.world


def _size(args: argparse.Namespace):
    from qpservo.cli.run import _image_size

    return _image_size(args.image_size)


def cmd_run_port(args: argparse.Namespace) -> int:
    from qpservo.run.port_runner import (
        PortEpisodeOptions,
        print_port_summary,
        run_port_episode_file,
    )

    out = args.out or f"runs/{Path(args.task).stem}-{args.seed}"
    opts = PortEpisodeOptions(
        seed=args.seed, world=_world(args), image_size=_size(args), video=not args.no_video
    )
    try:
        report = run_port_episode_file(args.task, out_dir=out, options=opts)
    except KeyboardInterrupt:
        print(f"\ninterrupted; partial report in {out}/report.json", file=sys.stderr)
        return 130
    except ValueError as exc:
        print(f"qpservo run: {exc}", file=sys.stderr)
        return 2
    print_port_summary(report, out)
    return 0 if report.get("success") else 1


def _job(job: dict) -> dict:
    from qpservo.run.port_runner import PortEpisodeOptions, run_port_episode_file

    try:
        return run_port_episode_file(
            job["task"], out_dir=job["out"], options=PortEpisodeOptions(**job["options"])
        )
    except Exception as exc:
        return {
            "success": False,
            "status": "crashed",
            "stop_reason": f"{type(exc).__name__}: {exc}",
        }


def cmd_bench_port(args: argparse.Namespace, paths: list[str]) -> int:
    from qpservo.run.port_bench import aggregate_port, markdown_port_table
    from qpservo.run.report import write_json_atomic

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [
        {
            "task": p,
            "name": Path(p).stem,
            "seed": s,
            "out": str(out / "episodes" / f"{Path(p).stem}-{s}"),
            "options": {
                "seed": s,
                "world": _world(args),
                "image_size": _size(args),
                "video": False,
            },
        }
        for p in paths
        for s in range(args.reps)
    ]
    results: list[tuple[str, int, dict]] = []
    t0 = time.perf_counter()

    def done(job: dict, rep: dict) -> None:
        results.append((job["name"], job["seed"], rep))
        ok = sum(bool(r.get("success")) for _, _, r in results)
        print(f"\r{len(results)}/{len(jobs)} episodes ({ok} ok)", end="", file=sys.stderr)
        rows = aggregate_port(results)
        write_json_atomic(out / "bench.json", rows)
        write_json_atomic(
            out / "episodes.json", [{"task": t, "seed": s, "report": r} for t, s, r in results]
        )
        (out / "bench.md").write_text(markdown_port_table(rows), encoding="utf-8")

    if args.workers <= 1:
        for job in jobs:
            done(job, _job(job))
    else:
        with ProcessPoolExecutor(max_workers=args.workers, mp_context=get_context("spawn")) as pool:
            futs = {pool.submit(_job, j): j for j in jobs}
            for f in as_completed(futs):
                done(futs[f], f.result())
    print(file=sys.stderr)
    print(markdown_port_table(aggregate_port(results)))
    wall = time.perf_counter() - t0
    print(f"{len(jobs)} episodes in {wall / 60:.1f} min; written {out}/bench.json, bench.md")
    return 0
