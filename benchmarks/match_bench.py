"""Shape-matching benchmark (qpservo.perception.shape_match) on one thread.

* Synthetic set: a plain ring, a keyed ring (a notch on its outer edge) and an L-shaped
  bracket, rendered with exact area coverage at known sub-pixel poses (full rotation
  circle, isotropic and anisotropic scale 0.85-1.15) under seven conditions (nominal
  isotropic, anisotropic, lighting gradient, x0.2 exposure, noise, an occluded quarter,
  blur): position / angle / scale errors (median, p95, max) and misses.
* Speed at 640x480: the cold full search (full rotation range, scale 0.85-1.15) and
  tracking (a window around the previous pose) per frame, cv2.setNumThreads(1), with the
  machine's load and the time of a fixed reference operation measured in the same run.
* Moments of the matched ring region (exact, from its polygons) against moments of a raw
  segmentation-like mask (overflowing in bright light, losing blocks in the dark), both
  against the exact moments of the true region.
* ``--renders DIR``: the same accuracy and moment figures on a folder of rendered frames
  with ground truth (the MuJoCo refuelling-port renders, when they exist; see the docs
  for the truth.json layout); ``--teach polygon`` adds templates taught from the taught
  view's projected top-face polygons (the part's geometry, a CAD-style template).

    .venv/bin/python benchmarks/match_bench.py [--quick] [--json out.json] [--renders DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one thread: process CPU time is then one core's

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from match_renders import polygon_check, renders, report_polygon, stats  # noqa: E402
from match_renders import report as report_renders  # noqa: E402

from qpservo.perception.shape_match import (  # noqa: E402
    Region,
    ShapeModel,
    central_moments,
    ellipse_axes,
)
from qpservo.testing.shapes import (  # noqa: E402
    Lighting,
    Pose,
    Shape,
    bracket,
    coverage,
    keyed_ring,
    ragged_mask,
    render,
    ring,
)

SIZE = (640, 480)
MIN_SCORE = 0.5
MISS_PX = 2.0  # a match farther than this from the truth counts as a miss
REPEATS = 3  # each frame is searched this often: the first run and the best are reported
CONDITIONS = {
    "iso": (False, Lighting()),
    "aniso": (True, Lighting()),
    "gradient": (True, Lighting(gradient=0.8)),
    "dark_x0.2": (True, Lighting(exposure=0.2)),
    "noise": (True, Lighting(noise_sigma=8.0)),
    "occluded_quarter": (True, Lighting(occlusion=0.25)),
    "blur": (True, Lighting(blur_sigma=2.0)),
}
ANCHORS = [
    ("paper (Sun et al. 2022)", "about 10 frames/s with the pyramid (~100 ms/frame)"),
    ("HALCON shape-based matching", "~0.1 px / 0.1 deg after least-squares refinement"),
    (
        "meiqua/shape_based_matching (line2Dup)",
        "1024x1024, 360 rotations in ~67 ms; mean 1.2 px / 1 deg, up to 4-5 px / 3 deg "
        "vs HALCON, no refinement (its issues)",
    ),
    ("OpenCV-contrib linemod", "8-bin quantised orientations, integer score 0-100"),
]


def template(shape: Shape) -> tuple[ShapeModel, np.ndarray]:
    """The model from the shape's exact mask at the identity pose, and that pose's origin."""
    c0 = np.array([130.0, 125.0])
    cov = coverage(shape, Pose(*c0), (260, 250))
    return ShapeModel.from_mask(cov), c0


def truth_of(model: ShapeModel, c0: np.ndarray, pose: Pose) -> np.ndarray:
    """Where the model's reference point lands under the true pose, (2,) [px]."""
    return pose.apply((model.ref - c0)[None])[0]


def draw_pose(rng, shape: Shape, aniso: bool) -> Pose:
    ang = float(rng.uniform(-180, 180))
    sx = float(rng.uniform(0.85, 1.15))
    sy = float(rng.uniform(0.85, 1.15)) if aniso else sx
    return Pose(float(rng.uniform(200, 440)), float(rng.uniform(150, 330)), ang, sx, sy)


def errors(model, c0, pose: Pose, m) -> dict:
    t = truth_of(model, c0, pose)
    row = {"pos_px": float(np.hypot(m.x - t[0], m.y - t[1])), "score": m.score}
    if m.angle_deg is not None:
        row["angle_deg"] = float(abs((m.angle_deg - pose.angle_deg + 180) % 360 - 180))
        sx, sy = pose.scale_x, pose.scale_y
    else:  # a symmetric template: compare the matched ellipse with the true one
        phi, sx, sy = ellipse_axes(pose.matrix())
        if abs(sx / sy - 1) > 0.03:  # the axes are defined
            d = (m.axis_angle_deg - np.degrees(phi) + 90) % 180 - 90
            row["axis_angle_deg"] = float(abs(d))
    row["scale_pct"] = [100 * abs(m.scale_x / sx - 1), 100 * abs(m.scale_y / sy - 1)]
    return row


def synthetic(n_per: int, seed: int) -> tuple[list[dict], dict]:
    rows, times = [], {}
    for shape in (ring(), keyed_ring(), bracket()):
        model, c0 = template(shape)
        model.find(render(shape, Pose(320, 240)), min_score=MIN_SCORE)  # warm the cache
        rng = np.random.default_rng(seed)
        for cond, (aniso, light) in CONDITIONS.items():
            for k in range(n_per):
                pose = draw_pose(rng, shape, aniso)
                img = render(shape, pose, size=SIZE, lighting=light, seed=seed + k)
                dts, cpu = [], []
                for _ in range(REPEATS):
                    t0, c0_ = time.perf_counter(), time.process_time()
                    ms = model.find(img, min_score=MIN_SCORE)
                    dts.append(1e3 * (time.perf_counter() - t0))
                    cpu.append(1e3 * (time.process_time() - c0_))
                row: dict[str, Any] = {
                    "shape": shape.name, "condition": cond, "ms": dts[0], "pose": vars(pose)
                }  # fmt: skip
                row["ms_best"] = min(dts)
                row["cpu_ms"] = cpu[0]
                if ms:
                    row.update(errors(model, c0, pose, ms[0]))
                row["miss"] = (not ms) or row["pos_px"] > MISS_PX
                if shape.name == "ring":
                    row["angle_reported_none"] = bool(ms) and ms[0].angle_deg is None
                rows.append(row)
        times[shape.name] = [r["ms"] for r in rows if r["shape"] == shape.name]
        times[shape.name + "/best"] = [r["ms_best"] for r in rows if r["shape"] == shape.name]
        times[shape.name + "/cpu"] = [r["cpu_ms"] for r in rows if r["shape"] == shape.name]
    return rows, times


def summarise(rows: list[dict], key=None) -> dict:
    ok = [r for r in rows if not r["miss"]]
    return {
        "frames": len(rows),
        "misses": sum(r["miss"] for r in rows),
        "pos_px": stats([r["pos_px"] for r in ok]),
        "angle_deg": stats([r["angle_deg"] for r in ok if "angle_deg" in r]),
        "axis_angle_deg": stats([r["axis_angle_deg"] for r in ok if "axis_angle_deg" in r]),
        "scale_pct": stats([s for r in ok for s in r["scale_pct"]]),
        "score": stats([r["score"] for r in ok]),
    }


def tracking(n_frames: int, seed: int) -> dict:
    """A smooth 640x480 sequence per shape: cold search on frame 0, then track()."""
    out = {}
    for shape in (ring(), keyed_ring(), bracket()):
        model, c0 = template(shape)
        rng = np.random.default_rng(seed)
        p = np.array([260.0, 200.0, 10.0, 0.95, 1.05])
        v = np.array([3.0, 2.0, 1.5, 0.004, -0.003])
        if shape.name == "ring":
            p[2] = v[2] = 0.0
        prev, ms_list, best_list, cpu_list, errs, lost = None, [], [], [], [], 0
        for f in range(n_frames):
            pose = Pose(*p)
            img = render(shape, pose, size=SIZE, seed=seed + f)
            if prev is None:
                m = model.find(img, min_score=MIN_SCORE)
            else:
                dts, cpu = [], []
                for _ in range(REPEATS):
                    t0, c0_ = time.perf_counter(), time.process_time()
                    m = model.track(img, prev, min_score=MIN_SCORE)
                    dts.append(1e3 * (time.perf_counter() - t0))
                    cpu.append(1e3 * (time.process_time() - c0_))
                ms_list.append(dts[0])
                best_list.append(min(dts))
                cpu_list.append(cpu[0])
            if not m:
                lost += 1
                prev = None
            else:
                prev = m[0]
                errs.append(errors(model, c0, pose, prev))
            p = p + v * (1 + 0.2 * rng.standard_normal(5))
        out[shape.name] = {
            "ms": stats(ms_list),
            "ms_best": stats(best_list),
            "cpu_ms": stats(cpu_list),
            "lost": lost,
            "pos_px": stats([e["pos_px"] for e in errs]),
            "angle_deg": stats([e["angle_deg"] for e in errs if "angle_deg" in e]),
        }
    return out


def reference_ms(n: int = 20) -> float:
    """A fixed reference operation timed in the same run (machine-load yardstick):
    cv2.matchTemplate TM_CCOEFF_NORMED of a 160x160 patch in a 640x480 frame."""
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (480, 640), np.uint8)
    tpl = img[100:260, 200:360].copy()
    cv2.matchTemplate(img, tpl, cv2.TM_CCOEFF_NORMED)
    best = np.inf
    for _ in range(n):
        t0 = time.perf_counter()
        cv2.matchTemplate(img, tpl, cv2.TM_CCOEFF_NORMED)
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best


def region_moment_errors(m: dict, truth: dict) -> dict:
    """Centroid [px], area [%] and second-order central moments [% of mu20 + mu02]."""
    cm, ct = central_moments(m), central_moments(truth)
    norm = ct[(2, 0)] + ct[(0, 2)]
    return {
        "centroid_px": float(
            np.hypot(
                m[(1, 0)] / m[(0, 0)] - truth[(1, 0)] / truth[(0, 0)],
                m[(0, 1)] / m[(0, 0)] - truth[(0, 1)] / truth[(0, 0)],
            )
        ),
        "area_pct": float(100 * abs(m[(0, 0)] / truth[(0, 0)] - 1)),
        "mu2_pct": float(100 * max(abs(cm[k] - ct[k]) for k in cm) / norm),
    }


def mask_moments(mask: np.ndarray) -> dict:
    mm = cv2.moments(mask.astype(np.uint8), binaryImage=True)
    return {(p, q): mm[f"m{p}{q}"] for p in range(3) for q in range(3) if p + q <= 2}


def moments_table(n: int, seed: int) -> dict:
    regimes = {"bright": Lighting(exposure=1.6), "dark": Lighting(exposure=0.2)}
    out = {}
    for shape in (ring(), keyed_ring()):
        model, c0 = template(shape)
        rng = np.random.default_rng(seed)
        for name, light in regimes.items():
            raw, matched = [], []
            for k in range(n):
                pose = draw_pose(rng, shape, aniso=True)
                img = render(shape, pose, size=SIZE, lighting=light, seed=seed + k)
                true_region = Region(
                    (pose.apply(shape.contours[0]),),
                    tuple(pose.apply(c) for c in shape.contours[1:]),
                )
                truth = true_region.moments(2)
                mask = ragged_mask(shape, pose, size=SIZE, regime=name, seed=seed + k)
                raw.append(region_moment_errors(mask_moments(mask), truth))
                ms = model.find(img, min_score=MIN_SCORE)
                if ms:
                    matched.append(region_moment_errors(ms[0].region.moments(2), truth))
            out[f"{shape.name}/{name}"] = {
                key: {
                    "raw_mask": stats([r[key] for r in raw]),
                    "matched": stats([r[key] for r in matched]),
                }
                for key in ("centroid_px", "area_pct", "mu2_pct")
            } | {"matched_frames": len(matched), "frames": n}
    return out


def fmt(s: dict, unit: str = "") -> str:
    if not s.get("n"):
        return "-"
    return f"{s['median']:.3f} / {s['p95']:.3f} / {s['max']:.3f}{unit}"


def report(res: dict) -> None:
    print(f"load average at start {res['load_start']}, at end {res['load_end']} (2 cores)")
    print(
        f"reference op (matchTemplate 160^2 in 640x480, best of 20): {res['reference_ms']:.1f}"
        f" ms at start, {res['reference_ms_end']:.1f} ms at end"
    )
    print("\nsynthetic set: median / p95 / max")
    print(
        f"{'':28s} {'frames':>6s} {'miss':>4s}  {'position px':>24s}  {'angle deg':>24s}"
        f"  {'scale %':>24s}"
    )
    for key, s in res["synthetic_summary"].items():
        print(
            f"{key:28s} {s['frames']:6d} {s['misses']:4d}  {fmt(s['pos_px']):>24s}  "
            f"{fmt(s['angle_deg']):>24s}  {fmt(s['scale_pct']):>24s}"
        )
    print(f"symmetric ring: rotation reported unobservable on {res['ring_angle_none']}")
    ax = res["synthetic_summary"]["ring"]["axis_angle_deg"]
    print(f"symmetric ring: matched ellipse axis angle error {fmt(ax)} deg (anisotropic frames)")
    print(
        "\nspeed at 640x480, one thread: median / p95 / max ms per frame: wall time of a "
        f"frame's first run | best wall time of {REPEATS} runs | process CPU time of the first"
    )
    for shape in res["first_call_ms"]:
        t = res["cold_ms"]
        print(
            f"  cold   {shape:17s} {fmt(t[shape]):>24s} | {fmt(t[shape + '/best']):>24s} | "
            f"{fmt(t[shape + '/cpu']):>24s}"
        )
    for shape, s in res["tracking"].items():
        print(
            f"  track  {shape:17s} {fmt(s['ms']):>24s} | {fmt(s['ms_best']):>24s} | "
            f"{fmt(s['cpu_ms']):>24s}"
        )
    print(
        "  a model's first call at a new image size also builds its FFT kernels: "
        + ", ".join(f"{k} {v:.0f} ms" for k, v in res["first_call_ms"].items())
    )
    for shape, s in res["tracking"].items():
        print(
            f"  tracking {shape}: lost {s['lost']}, position {fmt(s['pos_px'])} px, "
            f"angle {fmt(s['angle_deg'])} deg"
        )
    print("\nanchors (from the issue, not measured here):")
    for name, fig in ANCHORS:
        print(f"  {name:40s} {fig}")
    print("\nmoments vs the exact region: raw mask -> matched region (median / p95 / max)")
    for key, t in res["moments"].items():
        for q in ("centroid_px", "area_pct", "mu2_pct"):
            print(
                f"  {key:26s} {q:12s} {fmt(t[q]['raw_mask']):>26s}  ->  {fmt(t[q]['matched']):>26s}"
            )


def first_call_ms(shape: Shape) -> float:
    model, _ = template(shape)
    img = render(shape, Pose(320.0, 240.0), size=SIZE)
    t0 = time.perf_counter()
    model.find(img, min_score=MIN_SCORE)
    return 1e3 * (time.perf_counter() - t0)


def renders_only(args) -> None:
    """``--renders-only``: the renders table alone (with the load and the reference op)."""
    if args.renders is None:
        raise SystemExit("--renders-only needs --renders DIR")
    res: dict = {"load_start": [round(v, 2) for v in os.getloadavg()]}
    res["reference_ms"] = reference_ms()
    src = None if args.sources is None else tuple(args.sources.split(","))
    res["renders"] = renders(
        args.renders, sources=src, min_score=args.min_score, anisotropic=args.anisotropic,
        teach=args.teach,
    )  # fmt: skip
    res["reference_ms_end"] = reference_ms()
    res["load_end"] = [round(v, 2) for v in os.getloadavg()]
    print(
        f"load average {res['load_start']} -> {res['load_end']} (2 cores); reference op "
        f"{res['reference_ms']:.1f} -> {res['reference_ms_end']:.1f} ms"
    )
    report_renders(res["renders"])
    if args.teach == "polygon":
        res["polygon_template"] = polygon_check(
            args.renders, anisotropic=args.anisotropic is not False
        )
        report_polygon(res["polygon_template"])
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=1, default=float))
        print(f"wrote {args.json}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="3 poses per shape and condition")
    ap.add_argument("--poses", type=int, default=10, help="poses per shape and condition")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--renders", type=Path, default=None)
    ap.add_argument("--renders-only", action="store_true", help="skip the synthetic set")
    ap.add_argument("--sources", default=None, help="renders: comma-separated sources")
    ap.add_argument("--min-score", type=float, default=None, help="renders: instead of truth's")
    ap.add_argument(
        "--isotropic", dest="anisotropic", action="store_false", default=None,
        help="renders: one scale per model (a tilt left to the homography), instead of truth's",
    )  # fmt: skip
    ap.add_argument(
        "--teach", choices=("masks", "polygon"), default="masks",
        help="renders: 'polygon' adds templates taught from the taught view's top-face "
        "polygons (truth.json's template.region): unet@poly, threshold@poly, unet@polymask",
    )  # fmt: skip
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    if args.renders_only:
        return renders_only(args)
    n = 3 if args.quick else args.poses
    res: dict = {"load_start": [round(v, 2) for v in os.getloadavg()]}
    res["reference_ms"] = reference_ms()
    res["first_call_ms"] = {s.name: first_call_ms(s) for s in (ring(), keyed_ring(), bracket())}
    rows, times = synthetic(n, args.seed)
    res["synthetic_summary"] = {"all": summarise(rows)}
    for shape in ("ring", "keyed_ring_notch", "bracket"):
        res["synthetic_summary"][shape] = summarise([r for r in rows if r["shape"] == shape])
    for cond in CONDITIONS:
        res["synthetic_summary"][cond] = summarise([r for r in rows if r["condition"] == cond])
    ring_rows = [r for r in rows if r["shape"] == "ring"]
    res["ring_angle_none"] = (
        f"{sum(r['angle_reported_none'] for r in ring_rows)}/{len(ring_rows)} frames"
    )
    res["cold_ms"] = {k: stats(v) for k, v in times.items()}
    res["tracking"] = tracking(12 if args.quick else 40, args.seed)
    res["moments"] = moments_table(3 if args.quick else 10, args.seed)
    if args.renders:
        res["renders"] = renders(
            args.renders, min_score=args.min_score, anisotropic=args.anisotropic,
            teach=args.teach,
        )  # fmt: skip
    res["reference_ms_end"] = reference_ms()
    res["load_end"] = [round(v, 2) for v in os.getloadavg()]
    res["rows"] = rows
    report(res)
    if "renders" in res:
        print("\nrenders (regime x source):")
        report_renders(res["renders"])
        if args.teach == "polygon":
            res["polygon_template"] = polygon_check(args.renders)
            report_polygon(res["polygon_template"])
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=1, default=float))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
