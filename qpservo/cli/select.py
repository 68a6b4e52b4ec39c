"""``qpservo select``: run the task's selector on a stereo pair of image files.

    qpservo select tasks/cylinder.yaml --left left.png --right right.png \\
        [--backend geometric|llm|replay] [--transcript t.json] [--record t.json] [--json out.json]

Prints the chosen points (with the semantic point each stands for), the core and
feature points and the relations; exit 0 on success, 2 on a user error (missing
file, object not found, invalid selection).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from relations.names import VIEWS

EXIT_OK = 0
EXIT_BAD = 2


def add_commands(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "select",
        help="pick the tracked peg/hole points and write the relations for a stereo pair",
        description="Run the task's selector (or --backend) on two image files.",
    )
    p.add_argument("task", help="task YAML file")
    p.add_argument("--left", required=True, help="left image (PNG/JPEG)")
    p.add_argument("--right", required=True, help="right image (PNG/JPEG)")
    p.add_argument("--backend", choices=["geometric", "llm", "replay"])
    p.add_argument("--transcript", help="replay: recorded transcript (JSON)")
    p.add_argument("--record", help="llm: write the transcript here (JSON)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", dest="json_out", help="write the selection as JSON here")
    p.set_defaults(func=run)


def _read(path: str) -> Any:
    import imageio.v3 as iio
    import numpy as np

    try:
        img = iio.imread(path)
    except FileNotFoundError:
        raise ValueError(f"image {path} does not exist") from None
    except Exception as exc:  # noqa: BLE001 - any decoder error is a user error here
        raise ValueError(f"cannot read image {path}: {exc}") from None
    img = np.asarray(img)
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"image {path}: expected 8-bit RGB, got {img.shape} {img.dtype}")
    return np.ascontiguousarray(img)


def run(args: Any) -> int:
    from qpservo.perception.segmentation import SegmentationError
    from qpservo.selectors import SelectionError, select
    from qpservo.task.spec import Task

    try:
        task = Task.from_yaml(args.task)
        upd = {}
        if args.backend:
            upd["backend"] = args.backend
        if args.transcript:
            upd["transcript"] = args.transcript
        if args.record:
            upd["record"] = args.record
        if upd:
            task = task.model_copy(update={"selector": task.selector.model_copy(update=upd)})
        images = {"left": _read(args.left), "right": _read(args.right)}
        sel = select(task, images, seed=args.seed)
    except (ValueError, SegmentationError, SelectionError, OSError) as exc:
        print(f"qpservo select: {exc}", file=sys.stderr)
        return EXIT_BAD
    d = sel.to_dict()
    print(f"selector: {sel.backend}")
    for view in VIEWS:
        for obj in ("peg", "hole"):
            c = getattr(sel, obj)[view].chosen
            print(
                f"  {view:5} {obj:4} ({c.uv[0]:7.2f}, {c.uv[1]:7.2f})  {c.semantic}: "
                f"{c.description} [{len(c.support)} supporting candidates]"
            )
    for phase, text in sel.relations.items():
        print(f"  {phase}: {text}")
    for note in sel.notes:
        print(f"  note: {note}")
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(d, indent=2), encoding="utf-8")
    return EXIT_OK
