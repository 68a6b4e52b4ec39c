"""Learned vs threshold segmentation on a held-out rendered set (``qpservo data render``).

    .venv/bin/python benchmarks/seg_bench.py --data DIR [--model M.onnx] [--json out.json]

On every sample of ``DIR/test``: the U-Net's masks (``UNetSegmenter``) and the HSV
baseline's (the task's default ``perception.*_hsv`` thresholds), both through the
perception path's clean-up (opening/closing, largest component: what ``segment`` keeps).
Prints per object and per regime the mean per-image foreground IoU, the binary mIoU of
the second paper's eq. 1 (mean of the foreground and background IoU, pixels pooled over
the set; paper 0.9719), and the time per frame on one thread through ``cv2.dnn``: the
network alone at its input size, and the whole step (resize, infer, upsample, arg-max)
on a 640x480 frame.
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


def evaluate(data: str, seg: UNetSegmenter) -> dict:
    s = PerceptionSettings()
    names = [c for c in read_classes(data) if c != "background"]
    methods = methods_for(names, seg, s)
    per: dict[str, dict[str, list[dict]]] = {"unet": {}, "hsv": {}}
    pooled = {m: np.zeros(4) for m in per}  # fg inter, fg union, bg inter, bg union
    for sample in read_split(data, "test"):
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


def timing(seg: UNetSegmenter, *, reps: int = 30) -> dict:
    """Median ms on one thread: the network at its input size, and ``segment`` on 640x480."""
    cv2.setNumThreads(1)
    w, h = seg.info.input_size
    rng = np.random.default_rng(0)
    small = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    frame = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    s = PerceptionSettings()

    def med(fn) -> float:
        fn()
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            fn()
            ts.append(1e3 * (time.perf_counter() - t0))
        return float(np.median(ts))

    return {
        "input_size": [w, h],
        "net_ms": med(lambda: seg.logits(small)),
        "segment_640x480_ms": med(lambda: seg.segment(frame)),
        "segment_cleanup_640x480_ms": med(lambda: unet_masks(seg, frame, s)),
        "hsv_640x480_ms": med(lambda: hsv_masks(frame, s)),
    }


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
    print(
        f"one thread: net {t['net_ms']:.1f} ms at {t['input_size'][0]}x{t['input_size'][1]}; "
        f"segment 640x480 {t['segment_640x480_ms']:.1f} ms (+ clean-up "
        f"{t['segment_cleanup_640x480_ms']:.1f} ms); hsv {t['hsv_640x480_ms']:.1f} ms"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="dataset folder with a test split")
    ap.add_argument("--model", default=str(MODELS_DIR / f"{FAMILY_MODELS['stereo']}.onnx"))
    ap.add_argument("--json", default=None, help="write the figures here")
    args = ap.parse_args()
    seg = UNetSegmenter(args.model, threads=1)
    res = evaluate(args.data, seg)
    res["timing"] = timing(seg)
    res["model"] = str(args.model)
    print_table(res)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
