"""Learned vs threshold segmentation on a held-out rendered set (``qpservo data render``).

    .venv/bin/python benchmarks/seg_bench.py --data DIR [--model M.onnx] [--json out.json]

On every sample of ``DIR/test``: the U-Net's masks (``UNetSegmenter``) and the HSV
baseline's (the task's default ``perception.*_hsv`` thresholds), both through the
perception path's clean-up (opening/closing, largest component: what ``segment`` keeps).
Prints per object and per regime the mean per-image foreground IoU, the binary mIoU of
the second paper's eq. 1 (mean of the foreground and background IoU, pixels pooled over
the set; paper 0.9719), and the time per frame on one thread through ``cv2.dnn``: the
network alone at its input size, and the whole step (resize, infer, upsample, arg-max,
edge refinement, clean-up) on a 640x480 frame. For the port family (``port_top``) the
baseline is the classical port segmenter and neither method gets the stereo clean-up.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from qpservo.learn.data import read_classes, read_split  # noqa: E402
from qpservo.perception.port_segmentation import (  # noqa: E402
    ClassicalPortSegmenter,
    SegmentationFailed,
)
from qpservo.perception.segmentation import (  # noqa: E402
    clean_mask,
    hsv_mask,
    iou,
    largest_component,
)
from qpservo.perception.unet import FAMILY_MODELS, MODELS_DIR, UNetSegmenter  # noqa: E402
from qpservo.settings import PerceptionSettings  # noqa: E402


def cleaned(raw: np.ndarray, s: PerceptionSettings) -> np.ndarray:
    return largest_component(clean_mask(raw, kernel_px=s.morph_kernel_px))[0]


def hsv_masks(img: np.ndarray, s: PerceptionSettings) -> dict[str, np.ndarray]:
    return {
        "peg": cleaned(hsv_mask(img, s.peg_hsv), s),
        "hole": cleaned(hsv_mask(img, s.hole_hsv), s),
    }


def unet_masks(seg: UNetSegmenter, img: np.ndarray, s: PerceptionSettings) -> dict:
    return {n: cleaned(m.astype(np.uint8) * 255, s) for n, m in seg.segment(img).items()}


def port_baseline(img: np.ndarray) -> dict[str, np.ndarray]:
    """The classical port segmenter's ``port_top`` (empty where it finds no port)."""
    try:
        return {"port_top": ClassicalPortSegmenter().segment(img)["port_top"]}
    except SegmentationFailed:
        return {"port_top": np.zeros(img.shape[:2], bool)}


def port_unet(seg: UNetSegmenter, img: np.ndarray) -> dict[str, np.ndarray]:
    """The U-Net's ``port_top`` as the port servo takes it (no clean-up: the hinge block is
    a component of its own)."""
    return {"port_top": seg.segment(img)["port_top"]}


def methods_for(names: list[str], seg: UNetSegmenter, s: PerceptionSettings):
    """(name, masks of an image) of the U-Net and its baseline for the dataset's family."""
    if names == ["port_top"]:
        return (("unet", lambda img: port_unet(seg, img)), ("hsv", port_baseline))
    return (("unet", lambda img: unet_masks(seg, img, s)), ("hsv", lambda i: hsv_masks(i, s)))


def evaluate(data: str, seg: UNetSegmenter, *, every: int = 1) -> dict:
    s = PerceptionSettings()
    names = [c for c in read_classes(data) if c != "background"]
    methods = methods_for(names, seg, s)
    per: dict[str, dict[str, list[dict]]] = {"unet": {}, "hsv": {}}
    pooled = {m: np.zeros(4) for m in per}  # fg inter, fg union, bg inter, bg union
    for sample in read_split(data, "test")[::every]:
        img, lab = sample.load()
        for method, fn in methods:
            masks = fn(img)
            row = {n: iou(masks[n], lab == 1 + names.index(n)) for n in names}
            per[method].setdefault(sample.regime, []).append(row)
            fg_pred = np.logical_or.reduce([masks[n] for n in names])
            fg = lab > 0
            pooled[method] += [
                np.count_nonzero(fg_pred & fg),
                np.count_nonzero(fg_pred | fg),
                np.count_nonzero(~fg_pred & ~fg),
                np.count_nonzero(~fg_pred | ~fg),
            ]
    out: dict = {"n_images": sum(len(v) for v in per["unet"].values()), "objects": names}
    for method, regimes in per.items():
        rows = [r for rs in regimes.values() for r in rs]
        pi = pooled[method]
        out[method] = {
            "iou": {n: float(np.mean([r[n] for r in rows])) for n in names},
            "iou_overall": float(np.mean([[r[n] for n in names] for r in rows])),
            "binary_miou": float(0.5 * (pi[0] / pi[1] + pi[2] / pi[3])),
            "per_regime": {
                g: {n: float(np.mean([r[n] for r in rs])) for n in names}
                | {
                    "n": len(rs),
                    "min_object": float(min(np.mean([r[n] for r in rs]) for n in names)),
                }
                for g, rs in sorted(regimes.items())
            },
        }
    return out


def timing(seg: UNetSegmenter, data: str, *, reps: int = 30, time_model: str | None = None) -> dict:
    """Median ms on one thread: the network at its input size, ``segment`` on 640x480
    (with and without the edge refinement), with the clean-up, HSV. Each as wall-clock
    time and as this process's CPU time (``time.process_time``: the machine is shared, and
    CPU time does not count the waits for other jobs). time_model: also the network of
    this ONNX file (e.g. the same weights exported at 256x256)."""
    cv2.setNumThreads(1)
    w, h = seg.info.input_size
    rng = np.random.default_rng(0)
    small = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    frame = _test_frame(data)
    s = PerceptionSettings()
    raw = UNetSegmenter(seg.path, refine=False)  # the same network, edges not refined

    def med(fn) -> dict:
        fn()
        wall, cpu = [], []
        for _ in range(reps):
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            wall.append(1e3 * (time.perf_counter() - t0))
            cpu.append(1e3 * (time.process_time() - c0))
        return {"wall_ms": float(np.median(wall)), "cpu_ms": float(np.median(cpu))}

    out: dict = {
        "input_size": [w, h],
        "net": med(lambda: seg.logits(small)),
        "segment_640x480_raw": med(lambda: raw.segment(frame)),
        "segment_640x480": med(lambda: seg.segment(frame)),
        "segment_cleanup_640x480": med(lambda: _whole_step(seg, frame, s)),
        "hsv_640x480": med(lambda: hsv_masks(frame, s)),
    }
    if "port_top" in seg.names:
        out["classical_port_640x480"] = med(lambda: port_baseline(frame))
    if time_model:
        other = UNetSegmenter(time_model)
        ow, oh = other.info.input_size
        img = rng.integers(0, 256, (oh, ow, 3), dtype=np.uint8)
        out["time_model"] = {"path": time_model, "input_size": [ow, oh]} | med(
            lambda: other.logits(img)
        )
    return out


def _test_frame(data: str) -> np.ndarray:
    """The first held-out image, upsampled to a 640x480 frame (objects in view, so the
    edge refinement has edges to work on, as in a run)."""
    img, _ = read_split(data, "test")[0].load()
    return cv2.resize(img, (640, 480), interpolation=cv2.INTER_LINEAR)


def _whole_step(seg: UNetSegmenter, frame: np.ndarray, s: PerceptionSettings) -> dict:
    if "port_top" in seg.names:
        return seg.segment(frame)
    return unet_masks(seg, frame, s)


def print_table(res: dict) -> None:
    names = res["objects"]
    print(f"held-out images: {res['n_images']}")
    print(f"{'regime':<12} {'n':>4}  " + "  ".join(f"unet {n:<5} hsv {n:<5}" for n in names))
    regimes = res["unet"]["per_regime"]
    for g in regimes:
        cells = "  ".join(
            f"{res['unet']['per_regime'][g][n]:>10.3f} {res['hsv']['per_regime'][g][n]:>9.3f}"
            for n in names
        )
        print(f"{g:<12} {regimes[g]['n']:>4}  {cells}")
    for m in ("unet", "hsv"):
        r = res[m]
        ious = "  ".join(f"{n} {r['iou'][n]:.3f}" for n in names)
        print(
            f"{m}: foreground IoU overall {r['iou_overall']:.3f} ({ious}); "
            f"binary mIoU {r['binary_miou']:.4f} (paper 0.9719)"
        )
    t = res["timing"]
    w, h = t["input_size"]
    print("one thread, median ms (wall / CPU time of this process):")
    for key, what in (
        ("net", f"network at {w}x{h}"),
        ("segment_640x480_raw", "segment 640x480, no edge refinement"),
        ("segment_640x480", "segment 640x480 (resize, infer, upsample, arg-max, edges)"),
        ("segment_cleanup_640x480", "whole step (segment + clean-up)"),
        ("hsv_640x480", "HSV thresholds + clean-up (stereo)"),
        ("classical_port_640x480", "classical port segmenter"),
        ("time_model", "network of --time-model"),
    ):
        if key in t:
            extra = (
                f" at {t[key]['input_size'][0]}x{t[key]['input_size'][1]}"
                if key == "time_model"
                else ""
            )
            print(f"  {what}{extra}: {t[key]['wall_ms']:.1f} / {t[key]['cpu_ms']:.1f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="dataset folder with a test split")
    ap.add_argument("--model", default=str(MODELS_DIR / f"{FAMILY_MODELS['stereo']}.onnx"))
    ap.add_argument("--json", default=None, help="write the figures here")
    ap.add_argument("--no-refine", action="store_true", help="the network's masks as they are")
    ap.add_argument(
        "--chroma",
        action="store_true",
        help="refine the peg by chromaticity (the stereo loop's setting, unet.CHROMA)",
    )
    ap.add_argument(
        "--max-residual",
        type=float,
        default=None,
        help="the third-colour test of the refinement (the stereo loop's: 0.2)",
    )
    ap.add_argument(
        "--by-area",
        action="store_true",
        help="with --chroma: the brightness-weighted unmixing (unet_refine.band_area)",
    )
    ap.add_argument("--time-model", default=None, help="also time this ONNX's network")
    ap.add_argument("--every", type=int, default=1, help="every k-th held-out sample")
    args = ap.parse_args()
    seg = UNetSegmenter(
        args.model,
        threads=1,
        refine=not args.no_refine,
        chroma=("peg",) if args.chroma else (),
        max_residual=args.max_residual,
        by_area=args.by_area,
    )
    res = evaluate(args.data, seg, every=args.every)
    res["refine"] = not args.no_refine
    res["timing"] = timing(seg, args.data, time_model=args.time_model)
    res["model"] = str(args.model)
    print_table(res)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
