"""``qpservo data render TASK... --n N --out DIR [--test-n M] [--size WxH]``: render a
segmentation dataset (train split, and a held-out test split on disjoint seeds) from the
simulated world. Registered by ``sim.cli.add_commands`` (the ``qpservo.cli`` entry point).
Resumable: re-running the same command renders only the samples not yet in the index."""

from __future__ import annotations

import argparse
import sys


def add_commands(sub: argparse._SubParsersAction) -> None:
    data = sub.add_parser("data", help="segmentation datasets rendered from the sim")
    dsub = data.add_subparsers(dest="data_command", metavar="DATA_COMMAND")
    r = dsub.add_parser("render", help="render images + labels under randomised lighting")
    r.add_argument("tasks", nargs="+", help="task files (YAML) of one family (stereo or port)")
    r.add_argument("--n", type=int, required=True, help="training samples per task")
    r.add_argument(
        "--test-n", type=int, default=None, help="held-out samples per task (default: n // 4)"
    )
    r.add_argument("--out", required=True, help="dataset folder")
    r.add_argument("--size", default="320x240", metavar="WxH", help="render size")
    r.set_defaults(func=_cmd_render)
    data.set_defaults(func=lambda args: (data.print_help(), 2)[1])


def _cmd_render(args: argparse.Namespace) -> int:
    from qpservo.task.eye_in_hand import EyeInHandTask, task_mode
    from qpservo.task.spec import Task
    from sim.dataset import render_split

    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
        tasks = [
            EyeInHandTask.from_yaml(t) if task_mode(t) == "eye_in_hand" else Task.from_yaml(t)
            for t in args.tasks
        ]
        if args.n < 0:
            raise ValueError(f"--n must be >= 0, got {args.n}")
        test_n = args.n // 4 if args.test_n is None else args.test_n
        log = lambda m: print(m, end="", file=sys.stderr, flush=True)  # noqa: E731
        made = render_split(tasks, args.out, "train", args.n, size=(w, h), log=log)
        made += render_split(tasks, args.out, "test", test_n, size=(w, h), log=log)
    except (OSError, ValueError) as exc:
        print(f"qpservo data render: {exc}", file=sys.stderr)
        return 2
    print(f"rendered {made} new samples into {args.out}")
    return 0
