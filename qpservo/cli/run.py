"""``qpservo run``: one episode (the options it shares with ``qpservo bench``, in
``qpservo.cli.bench``, are here)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_commands(sub: argparse._SubParsersAction) -> None:
    _add_run(sub)


def _add_run(sub: argparse._SubParsersAction) -> None:
    run = sub.add_parser("run", help="run one peg-in-hole episode and write its report")
    run.add_argument("task", help="task file (YAML), e.g. tasks/cylinder.yaml")
    _episode_options(run)
    run.add_argument("--seed", type=int, default=0, help="random seed of the episode")
    run.add_argument("--trial", type=int, default=1, help="trial configuration (1-based)")
    run.add_argument("--out", default=None, help="output folder (default runs/<task>-<seed>)")
    run.add_argument("--no-video", action="store_true", help="skip the episode animation")
    run.add_argument("--quiet", action="store_true", help="no live progress line")
    run.add_argument(
        "--viewer",
        default=None,
        metavar="rerun[:FILE.rrd]",
        help="watch the run in Rerun (live), or record it to FILE.rrd (open it with "
        "`rerun FILE.rrd`); needs pip install 'qpservo[viewer]'",
    )
    run.add_argument(
        "--dry-run",
        action="store_true",
        help="connect to nothing; print the plan of what the world would command "
        "(hardware worlds, e.g. --world ur_rtde)",
    )
    run.set_defaults(func=_cmd_run)


def _episode_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--selector",
        choices=("geometric", "llm", "replay"),
        default=None,
        help="feature selector backend (default: the task file's)",
    )
    p.add_argument(
        "--transcript",
        default=None,
        help="replay selector: JSON transcript to replay (file or folder)",
    )
    p.add_argument(
        "--record",
        action="store_true",
        help="save each episode's selector transcript (replay it with "
        "--selector replay --transcript)",
    )
    p.add_argument("--controller", choices=("adaptive", "calibrated"), default="adaptive")
    p.add_argument("--world", default="sim", help="world backend (entry point qpservo.worlds)")
    p.add_argument(
        "--image-size",
        type=_image_size,
        default=None,
        metavar="WxH",
        help="camera resolution, e.g. 320x240 (default: the task file's)",
    )


def _image_size(text: str | tuple[int, int] | None) -> tuple[int, int] | None:
    """``WxH`` -> (width, height) [px]; an already parsed size is returned as it is."""
    if text is None or isinstance(text, tuple):
        return text
    try:
        w, h = (int(x) for x in text.lower().split("x"))
        if w <= 0 or h <= 0:
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expects WxH with positive integers such as 640x480, got {text!r}"
        ) from None
    return w, h


def _check_task(path: str, image_size: tuple[int, int] | None) -> None:
    """The task file loads and no phase's relation has an empty region (ValueError)."""
    from qpservo.task.regions import empty_regions
    from qpservo.task.spec import Task

    task = Task.from_yaml(path)
    size = image_size or (task.scene.camera.width, task.scene.camera.height)
    empty = empty_regions(task, size)
    if empty:
        raise ValueError("; ".join(e.message(size) for e in empty))


def check_writable(out: str | Path) -> None:
    """Make ``out`` (a folder) and prove a file can be written there, before the robot
    moves; ``OSError`` with what to fix otherwise."""
    path = Path(out)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".qpservo-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OSError(
            f"cannot write to the output folder {str(path)!r} ({exc.strerror or exc}); "
            "choose a writable --out"
        ) from None


def _cmd_run(args: argparse.Namespace) -> int:
    from qpservo.task.eye_in_hand import task_mode

    if task_mode(args.task) == "eye_in_hand":
        from qpservo.cli.port import cmd_run_port

        if args.dry_run or args.viewer:  # never run an episode the user did not ask for
            flag = "--dry-run" if args.dry_run else "--viewer"
            print(
                f"qpservo run: {flag} is for stereo tasks (not mode: eye_in_hand)", file=sys.stderr
            )
            return 2

        return cmd_run_port(args)
    from qpservo.run.runner import EpisodeOptions, run_episode_file
    from qpservo.run.safety import Terminated, terminate_on_signals

    out = args.out or f"runs/{Path(args.task).stem}-{args.seed}"
    opts = EpisodeOptions(
        seed=args.seed,
        trial=args.trial,
        selector=args.selector,
        transcript=args.transcript,
        controller=args.controller,
        world=args.world,
        image_size=args.image_size,
        video=not args.no_video,
        progress=not args.quiet,
        record=args.record,
        viewer=args.viewer,
    )
    if args.dry_run:
        return _dry_run(args)
    try:
        _check_task(args.task, args.image_size)
        check_writable(out)
        _check_viewer(args.viewer)
    except (OSError, ValueError, RuntimeError) as exc:
        print(f"qpservo run: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    try:
        with terminate_on_signals():
            report = run_episode_file(args.task, out_dir=out, options=opts)
    except KeyboardInterrupt:
        print(f"\ninterrupted; partial report in {out}/report.json", file=sys.stderr)
        return 130
    except Terminated as exc:
        print(f"\n{exc}; the arm was stopped; report in {out}/report.json", file=sys.stderr)
        return exc.exit_code
    except ValueError as exc:  # bad task file, bad relation, ... (clear messages)
        print(f"qpservo run: {exc}", file=sys.stderr)
        return 2
    from qpservo.run.summary import print_summary

    print_summary(report, out, video=not args.no_video)
    return 0 if report.get("success") else 1


def _check_viewer(text: str | None) -> None:
    """A ``--viewer`` that cannot open fails before the world opens (ValueError for the
    syntax, ViewerUnavailable naming the extra when rerun-sdk is missing)."""
    if text:
        from qpservo.run.viewer import ViewerSpec, require_rerun

        ViewerSpec.parse(text)
        require_rerun()


def _dry_run(args: argparse.Namespace) -> int:
    """``qpservo run TASK --world W --dry-run``: the world's plan, nothing connected."""
    from qpservo.run.runner import world_plan
    from qpservo.task.spec import Task

    try:
        _check_task(args.task, args.image_size)
        print(world_plan(args.world, Task.from_yaml(args.task), image_size=args.image_size))
    except (OSError, ValueError) as exc:
        print(f"qpservo run: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    return 0
