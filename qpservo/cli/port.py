"""``qpservo run`` / ``qpservo bench`` for eye-in-hand tasks (``mode: eye_in_hand``);
``qpservo.cli.run`` dispatches here by the task file's mode."""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import as_completed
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
    from qpservo.run.safety import Terminated, terminate_on_signals

    out = args.out or f"runs/{Path(args.task).stem}-{args.seed}"
    opts = PortEpisodeOptions(
        seed=args.seed, world=_world(args), image_size=_size(args), video=not args.no_video
    )
    try:
        with terminate_on_signals():  # SIGTERM: the loop's exit path stops the arm
            report = run_port_episode_file(args.task, out_dir=out, options=opts)
    except KeyboardInterrupt:
        print(f"\ninterrupted; partial report in {out}/report.json", file=sys.stderr)
        return 130
    except Terminated as exc:
        print(f"\n{exc}; the arm was stopped; report in {out}/report.json", file=sys.stderr)
        return exc.exit_code
    except ValueError as exc:
        print(f"qpservo run: {exc}", file=sys.stderr)
        return 2
    print_port_summary(report, out)
    return 0 if report.get("success") else 1


def _job(job: dict) -> dict:
    from qpservo.run.port_runner import PortEpisodeOptions, run_port_episode_file

    try:
        opts = dict(job["options"])
        opts["overrides"] = tuple(tuple(x) for x in opts.get("overrides", ()))
        return run_port_episode_file(
            job["task"], out_dir=job["out"], options=PortEpisodeOptions(**opts)
        )
    except Exception as exc:
        return {
            "success": False,
            "status": "crashed",
            "stop_reason": f"{type(exc).__name__}: {exc}",
        }


def default_chains() -> list[str]:
    """The threshold chains, and the unet ones when a port model is shipped."""
    from qpservo.perception.unet import FAMILY_MODELS, MODELS_DIR

    unet = (MODELS_DIR / f"{FAMILY_MODELS['port']}.onnx").is_file()
    seg = ("threshold", "unet") if unet else ("threshold",)
    return [f"{s}+{f}" for s in seg for f in ("mask", "matched")]


def cmd_bench_port(args: argparse.Namespace, paths: list[str]) -> int:
    from qpservo.run.port_bench import aggregate_port, markdown_port_table
    from qpservo.run.report import write_json_atomic

    if getattr(args, "lighting", None) is not None or getattr(args, "chains", None):
        return cmd_bench_port_lighting(args, paths)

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

    if args.workers <= 1 and getattr(args, "executor", "pool") == "pool":
        for job in jobs:
            done(job, _job(job))
    else:
        _run_pooled(args, jobs, done)
    print(file=sys.stderr)
    print(markdown_port_table(aggregate_port(results)))
    wall = time.perf_counter() - t0
    print(f"{len(jobs)} episodes in {wall / 60:.1f} min; written {out}/bench.json, bench.md")
    return 0


def _run_pooled(args: argparse.Namespace, jobs: list[dict], done) -> None:
    """Every job on the bench's executor (``--executor pool|ray``, ``qpservo.cli.bench``),
    ``done(job, report)`` as each finishes; an episode whose worker was lost twice is
    reported as ``lost`` (:func:`qpservo.run.ray_pool.outcome`)."""
    from qpservo.cli.bench import _executor
    from qpservo.run.ray_pool import outcome

    with _executor(args) as pool:
        futs = {pool.submit(_job, j): j for j in jobs}
        for f in as_completed(futs):
            done(futs[f], outcome(f))


def cmd_bench_port_lighting(args: argparse.Namespace, paths: list[str]) -> int:
    """Regime x chain x seed per task: bench.md, bench.json, episodes.json, bench.png."""
    if getattr(args, "executor", "pool") != "pool":
        print(
            "qpservo bench: --lighting/--chains runs on this machine's process pool "
            "(--workers); --executor ray is not supported there (drop --lighting/--chains, "
            "or --executor)",
            file=sys.stderr,
        )
        return 2
    from qpservo.run.port_lighting_bench import (
        aggregate_lighting,
        markdown_lighting_table,
    )
    from qpservo.run.report import write_json_atomic

    parsed = _lighting_plan(args)
    if parsed is None:
        return 2
    regimes, chains = parsed
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = _lighting_jobs(args, paths, regimes, chains, out)
    results: list = []
    t0 = time.perf_counter()

    def done(job: dict, rep: dict) -> None:
        results.append((*job["key"], job["seed"], rep))
        ok = sum(bool(r[-1].get("success")) for r in results)
        el = time.perf_counter() - t0
        print(f"\r{len(results)}/{len(jobs)} episodes ({ok} ok, {el / 60:.1f} min)", end="",
              file=sys.stderr)  # fmt: skip
        rows = aggregate_lighting([r for r in results if r[1] != "task"] or results)
        write_json_atomic(out / "bench.json", rows)
        write_json_atomic(
            out / "episodes.json",
            [{"task": t, "regime": g, "chain": c, "seed": s, "report": r}
             for t, g, c, s, r in results],
        )  # fmt: skip
        (out / "bench.md").write_text(markdown_lighting_table(rows), encoding="utf-8")

    if args.workers <= 1:
        for job in jobs:
            done(job, _job(job))
    else:
        _run_pooled(args, jobs, done)
    print(file=sys.stderr)
    _lighting_summary(out, results, paths, chains)
    wall = time.perf_counter() - t0
    print(f"{len(jobs)} episodes in {wall / 60:.1f} min; written {out}/bench.json, bench.md, "
          "bench.png")  # fmt: skip
    return 0


def _lighting_plan(args: argparse.Namespace):
    """The regimes and (chain, episodes) of a lighting bench, or None after printing why
    they are wrong (an unknown preset or chain, a unet chain without a shipped model)."""
    from qpservo.run.port_lighting_bench import parse_chain_reps, parse_lighting

    try:
        names = parse_lighting(args.lighting)
        regimes: list[str | None] = list(names) if names else [None]
        chains = parse_chain_reps(args.chains or ",".join(default_chains()), args.reps)
    except ValueError as exc:
        print(f"qpservo bench: {exc}", file=sys.stderr)
        return None
    if any(c.startswith("unet") for c, _ in chains) and "unet+mask" not in default_chains():
        print(
            "qpservo bench: the unet chains need a port model (qpservo/models/unet_port.onnx "
            "is not shipped yet; train one with qpservo train-seg on a port dataset)",
            file=sys.stderr,
        )
        return None
    return regimes, chains


def _lighting_summary(out: Path, results: list, paths: list[str], chains: list) -> None:
    """The finished lighting bench's figure (bench.png) and table (printed)."""
    from qpservo.run.port_lighting_bench import (
        aggregate_lighting,
        markdown_lighting_table,
        plot_lighting_bench,
    )

    rows = aggregate_lighting(results)
    stems = ", ".join(sorted({Path(p).stem for p in paths}))
    counts = ", ".join(f"{c} {n}" for c, n in chains)
    plot_lighting_bench(
        out / "bench.png", rows, title=f"{stems}: seeded episodes per regime ({counts})"
    )
    print(markdown_lighting_table(rows))


def _lighting_jobs(
    args: argparse.Namespace, paths: list[str], regimes: list, chains: list, out: Path
) -> list[dict]:
    """One job per task x regime x chain x seed (``chains``: ``[(chain, episodes)]``)."""
    from qpservo.run.port_lighting_bench import chain_overrides

    jobs = []
    for p in paths:
        for g in regimes:
            for c, reps in chains:
                light = (("scene.lighting", g),) if g else ()
                first = int(getattr(args, "first_seed", 0) or 0)
                for s in range(first, first + reps):
                    jobs.append(
                        {
                            "task": p,
                            "key": (Path(p).stem, g or "task", c),
                            "seed": s,
                            "out": str(out / "episodes" / f"{Path(p).stem}-{g}-{c}-{s}"),
                            "options": {
                                "seed": s,
                                "world": _world(args),
                                "image_size": _size(args),
                                "video": False,
                                "plots": s == 0,  # one episode's pictures per cell
                                "overrides": light + chain_overrides(c),
                            },
                        }
                    )
    return jobs


def add_lighting_options(bench: argparse.ArgumentParser) -> None:
    """The bench across lighting presets (sim/lighting.py) and perception chains."""
    bench.add_argument(
        "--lighting",
        default=None,
        help="lighting presets to bench ('all' or comma-separated names; default: the task "
        "file's): regime x chain for eye-in-hand tasks, regime x segmenter for peg-in-hole",
    )
    bench.add_argument(
        "--chains",
        default=None,
        help="eye-in-hand tasks: perception chains segmenter+features, comma-separated "
        "(default with --lighting: threshold+mask,threshold+matched, and the unet chains "
        "when a port model is shipped)",
    )
    bench.add_argument(
        "--first-seed",
        type=int,
        default=0,
        help="eye-in-hand tasks with --lighting/--chains: seeds first-seed .. first-seed + N - 1 "
        "per cell (default 0; a second run with --first-seed N extends the first one)",
    )
    bench.add_argument(
        "--segmenters",
        default="hsv,unet",
        help="peg-in-hole tasks with --lighting: perception.segmenter values to bench side "
        "by side (comma-separated: hsv, unet)",
    )
