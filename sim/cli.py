"""``qpservo sim ...``: commands of the simulated world (found via the ``qpservo.cli`` entry
point group).

    qpservo sim show tasks/cylinder.yaml --out DIR [--trial N] [--seed N] [--size WxH]

writes ``DIR/<task>_left.png``, ``DIR/<task>_right.png`` (the two cameras) and
``DIR/<task>_overview.png`` (a third-person view), and prints the ground truth.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from relations.names import VIEWS


def add_commands(sub: argparse._SubParsersAction) -> None:
    sim = sub.add_parser("sim", help="the simulated MuJoCo world")
    simsub = sim.add_subparsers(dest="sim_command", metavar="SIM_COMMAND")
    show = simsub.add_parser("show", help="render both cameras and a third-person view (PNG)")
    show.add_argument("task", help="task file (YAML), e.g. tasks/cylinder.yaml")
    show.add_argument("--out", required=True, help="output folder")
    show.add_argument("--trial", type=int, default=1, help="trial (1-based); 0 = random")
    show.add_argument("--seed", type=int, default=0)
    show.add_argument("--size", default=None, metavar="WxH", help="camera resolution")
    show.add_argument("--no-jitter", action="store_true", help="exact trial, no randomisation")
    show.set_defaults(func=_cmd_show)
    sim.set_defaults(func=lambda args: (sim.print_help(), 2)[1])
    from sim import data_cli

    data_cli.add_commands(sub)  # ``qpservo data ...``


def _cmd_show(args: argparse.Namespace) -> int:
    import imageio.v3 as iio

    from qpservo.task.spec import Task
    from sim.world import open_world

    size = None
    if args.size:
        try:
            w, h = (int(x) for x in args.size.lower().split("x"))
        except ValueError:
            print(f"qpservo sim show: --size expects WxH, got {args.size!r}", file=sys.stderr)
            return 2
        size = (w, h)
    try:
        task = Task.from_yaml(args.task)
        world = open_world(
            task,
            seed=args.seed,
            trial=args.trial or None,
            image_size=size,
            randomize=not args.no_jitter,
        )
    except (OSError, ValueError) as exc:
        print(f"qpservo sim show: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with world:
        left, right = world.capture()
        paths = {
            "left": out / f"{task.name}_left.png",
            "right": out / f"{task.name}_right.png",
            "overview": out / f"{task.name}_overview.png",
        }
        iio.imwrite(paths["left"], left)
        iio.imwrite(paths["right"], right)
        iio.imwrite(paths["overview"], world.render_overview())
        t = world.truth()
    print(f"{task.name}: {world.trial_name} (seed {args.seed}), images {world.image_size}")
    print(f"  peg point  {t.peg_point.round(4)} m, hole point {t.hole_point.round(4)} m")
    for s in VIEWS:
        print(f"  {s:5s}: peg px {t.peg_px[s].round(1)}, hole px {t.hole_px[s].round(1)}")
    for k, p in paths.items():
        print(f"  wrote {p} ({k})")
    return 0
