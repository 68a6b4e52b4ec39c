"""Time of the learned segmentation step on one thread, piece by piece (issue 15's timing
criterion: the network <= 20 ms per 256x256 frame through cv2.dnn, the whole step <= 25 ms
per view).

    MUJOCO_GL=egl .venv/bin/python benchmarks/seg_timing_bench.py [--task tasks/hexagon.yaml]
        [--reps 30] [--json out.json]

The frame is the task's start view (left camera, 640x480, rendered by MuJoCo). Each piece
runs ``--reps`` times with ``cv2.setNumThreads(1)``; printed: the minimum wall time, and
the median and minimum CPU time of this thread (``time.thread_time``): on a shared
machine the wall time counts the waits for other jobs, CPU time does not (sharing the
caches still inflates it). The load average is printed beside. The 256x256 network is
the shipped stereo model's weights with the ONNX input rewritten to 256x256 (every layer
is convolutional; needs the ``onnx`` package, else that row is skipped).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from qpservo.perception.segmentation import (  # noqa: E402
    OBJECTS,
    segment,
    segment_object,
)
from qpservo.perception.unet import (  # noqa: E402
    FAMILY_MODELS,
    MODELS_DIR,
    UNetSegmenter,
    argmax_upsampled,
)
from qpservo.perception.unet_refine import refine_masks  # noqa: E402
from qpservo.task.spec import Task  # noqa: E402


def measure(fn, reps: int) -> dict:
    """{wall_min_ms, cpu_median_ms, cpu_min_ms} of ``reps`` calls after one warm-up."""
    fn()
    wall, cpu = [], []
    for _ in range(reps):
        t0, c0 = time.perf_counter(), time.thread_time()
        fn()
        cpu.append(1e3 * (time.thread_time() - c0))
        wall.append(1e3 * (time.perf_counter() - t0))
    return {
        "wall_min_ms": float(min(wall)),
        "cpu_median_ms": float(np.median(cpu)),
        "cpu_min_ms": float(min(cpu)),
    }


def net_at(model: Path, size: tuple[int, int]):
    """cv2.dnn network of ``model`` with its input rewritten to ``size`` (W, H), or None
    without the onnx package."""
    try:
        import onnx
    except ImportError:
        return None
    m = onnx.load(str(model))
    dims = m.graph.input[0].type.tensor_type.shape.dim
    dims[2].dim_value, dims[3].dim_value = size[1], size[0]
    del m.graph.value_info[:]
    for out in m.graph.output:
        for k in (2, 3):
            out.type.tensor_type.shape.dim[k].ClearField("dim_value")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "net.onnx"
        onnx.save(m, str(path))
        return cv2.dnn.readNetFromONNX(str(path))


def start_frame(task: Task) -> np.ndarray:
    import sim.world as sw

    with sw.open_world(task, seed=0, trial=1) as w:
        return w.capture()[0]


def pieces(task: Task, frame: np.ndarray) -> dict[str, Callable[[], object]]:
    """name -> zero-argument callable, in the order of the step."""
    model = MODELS_DIR / f"{FAMILY_MODELS['stereo']}.onnx"
    seg = UNetSegmenter(model)
    w, h = seg.info.input_size
    big_w, big_h = frame.shape[1], frame.shape[0]
    logits = seg.logits(frame)[0]
    lab = argmax_upsampled(logits, (big_w, big_h))
    masks = {n: lab == k for k, n in enumerate(seg.info.classes) if k > 0}
    refined = refine_masks(frame, masks, band_px=seg.band_px(big_w))
    raw = {n: refined[n].astype(np.uint8) * 255 for n in OBJECTS}
    unet = task.perception.model_copy(update={"segmenter": "unet", "unet_model": str(model)})
    hsv = task.perception.model_copy(update={"segmenter": "hsv"})
    rng = np.random.default_rng(0)
    out: dict[str, Callable[[], object]] = {
        f"resize {big_w}x{big_h} -> {w}x{h}": lambda: cv2.resize(
            frame, (w, h), interpolation=cv2.INTER_AREA
        ),
        f"network at {w}x{h} (blob + forward)": lambda: seg.logits(frame),
    }
    net256 = net_at(model, (256, 256))
    if net256 is not None:
        blob = rng.random((1, 3, 256, 256), np.float32)

        def run256() -> None:
            net256.setInput(blob)
            net256.forward()

        out["network at 256x256 (same weights)"] = run256
    out |= {
        "upsample logits + arg-max": lambda: argmax_upsampled(logits, (big_w, big_h)),
        "edge refinement (unet_refine)": lambda: refine_masks(
            frame, masks, band_px=seg.band_px(big_w)
        ),
        "clean-up, contours, sub-pixel edges (peg + hole)": lambda: [
            segment_object(frame, n, unet, raw=raw[n]) for n in OBJECTS
        ],
        "whole step: segment(), perception.segmenter unet": lambda: segment(frame, unet),
        "whole step: segment(), perception.segmenter hsv": lambda: segment(frame, hsv),
    }
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default=str(ROOT / "tasks" / "hexagon.yaml"))
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    task = Task.from_yaml(args.task)
    frame = start_frame(task)
    rows = {}
    load0 = os.getloadavg()
    print(f"{'piece':<52} {'wall min':>9} {'CPU median':>11} {'CPU min':>8}  [ms]")
    for name, fn in pieces(task, frame).items():
        r = measure(fn, args.reps)
        rows[name] = r
        print(
            f"{name:<52} {r['wall_min_ms']:>9.1f} {r['cpu_median_ms']:>11.1f} "
            f"{r['cpu_min_ms']:>8.1f}",
            flush=True,
        )
    load = [round(x, 1) for x in (*load0, *os.getloadavg())]
    print(f"load average (1, 5, 15 min) before: {load[:3]}, after: {load[3:]}")
    if args.json:
        Path(args.json).write_text(
            json.dumps({"pieces": rows, "load": load, "reps": args.reps}, indent=1) + "\n"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
