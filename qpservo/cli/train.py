"""``qpservo train-seg --data DIR --out MODEL.onnx``: train the segmentation U-Net.

Needs the ``train`` extra (PyTorch CPU, onnx): ``pip install 'qpservo[train]'`` with the
CPU wheel index (see docs/segmentation.md).
"""

from __future__ import annotations

import argparse
import sys


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train-seg", help="train the segmentation U-Net, export ONNX")
    p.add_argument("--data", required=True, help="dataset folder (qpservo data render)")
    p.add_argument("--out", required=True, help="output MODEL.onnx (+ .json, _ref.npz)")
    p.add_argument("--size", default="128x128", metavar="WxH", help="network input size")
    p.add_argument("--steps", type=int, default=300, help="Adam steps")
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--base", type=int, default=8, help="channels of the first level")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument(
        "--class-weights",
        choices=("sqrt", "none"),
        default="sqrt",
        help="cross-entropy class weights: inverse sqrt frequency, or none",
    )
    p.add_argument(
        "--targets",
        choices=("soft", "hard"),
        default="hard",
        help="hard: nearest-resized labels; soft: class fractions per network pixel",
    )
    p.add_argument(
        "--boundary-weight", type=float, default=1.0, help="weight of mixed (soft) pixels"
    )
    p.add_argument("--photometric", type=float, default=0.0, help="random gain/tint/gamma strength")
    p.add_argument(
        "--checkpoint", default=None, help="resumable state file (saved, and resumed if present)"
    )
    p.add_argument("--checkpoint-every", type=int, default=50, help="steps between saves")
    p.add_argument(
        "--init", default=None, help="start from these weights (a .pt checkpoint or an .onnx)"
    )
    p.add_argument(
        "--crop", default=None, metavar="WxH", help="train on windows around the objects"
    )
    p.set_defaults(func=_cmd_train)


def _cmd_train(args: argparse.Namespace) -> int:
    try:
        from qpservo.learn.train import train
    except ModuleNotFoundError as exc:
        if exc.name not in ("torch", "onnx"):
            raise
        print(
            f"qpservo train-seg: {exc.name} is not installed; install the train extra "
            "(pip install 'qpservo[train]' --extra-index-url "
            "https://download.pytorch.org/whl/cpu)",
            file=sys.stderr,
        )
        return 2
    try:
        w, h = _size(args.size)
        if args.crop is not None:
            _size(args.crop)
    except ValueError:
        print(
            f"qpservo train-seg: --size and --crop expect WxH, got {args.size!r} and {args.crop!r}",
            file=sys.stderr,
        )
        return 2
    try:
        res = train(
            args.data,
            args.out,
            size=(w, h),
            steps=args.steps,
            batch=args.batch,
            lr=args.lr,
            base=args.base,
            seed=args.seed,
            threads=args.threads,
            weighting=args.class_weights,
            targets=args.targets,
            boundary_weight=args.boundary_weight,
            photometric_strength=args.photometric,
            checkpoint=args.checkpoint,
            checkpoint_every=args.checkpoint_every,
            init=args.init,
            crop=None if args.crop is None else _size(args.crop),
            log=lambda m: print(m, file=sys.stderr, flush=True),
        )
    except (ValueError, RuntimeError) as exc:
        print(f"qpservo train-seg: {exc}", file=sys.stderr)
        return 2
    print(
        f"wrote {res.out} ({res.n_parameters} parameters, {res.n_samples} samples, "
        f"{res.steps} steps in {res.seconds:.0f} s, loss {res.losses[0]:.3f} -> "
        f"{res.losses[-1]:.3f})"
    )
    return 0


def _size(text: str) -> tuple[int, int]:
    w, h = (int(v) for v in text.lower().split("x"))
    return w, h
