"""Perception benchmark on the simulated world (640x480).

Measures, for the three peg/hole pairs x three trials x three lightings:

* segmentation IoU against MuJoCo's exact segmentation render;
* the semantic points (peg bottom-face centre, hole top-opening centre) against the
  same points computed on the exact segmentation (perception error) and against the
  true projections of the 3D points (perception + definition: what the end-to-end
  alignment inherits);
* per-frame times: segmentation, AKAZE candidates, LK tracking per stereo pair,
  re-anchoring per stereo pair, the geometric selection;
* a 10 s servo run per pair (tool moving to 3 cm above the hole, orientation held):
  plain LK drift next to semantic re-anchoring, both against the per-frame semantic
  point on the exact segmentation render.

    MUJOCO_GL=egl .venv/bin/python benchmarks/perception_bench.py [--quick] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from qpservo.perception.candidates import object_candidates  # noqa: E402
from qpservo.perception.observe import observe  # noqa: E402
from qpservo.perception.segmentation import iou, segment  # noqa: E402
from qpservo.perception.tracking import LKTracker, StereoTracker, to_gray  # noqa: E402
from qpservo.selectors import GeometricSelector  # noqa: E402
from qpservo.task.spec import Task  # noqa: E402
from qpservo.testing.simrun import exact_planes, exact_semantic, servo_frames  # noqa: E402

VIEWS = ("left", "right")
PAIRS = ("cylinder", "square", "hexagon")
LIGHTS = (1.0, 0.55, 1.5)


SUPERSAMPLE = 4  # the reference segmentation is rendered this much finer


def timeit(fn, n):
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return 1e3 * (time.perf_counter() - t0) / n


def stats(x):
    x = np.asarray(x, float)
    return {
        "median": float(np.median(x)),
        "p90": float(np.percentile(x, 90)),
        "max": float(x.max()),
        "n": int(len(x)),
    }


def static_sweep(trials, lights):
    import sim.world as sw

    rows = []
    for name in PAIRS:
        task = Task.from_yaml(ROOT / "tasks" / f"{name}.yaml")
        for trial in trials:
            w = sw.open_world(task, seed=trial, trial=trial)
            seg = {v: w.segmentation(v) for v in VIEWS}
            fine = {v: w.segmentation(v, supersample=SUPERSAMPLE) for v in VIEWS}
            truth = w.truth()
            base = w.model.light_diffuse.copy()
            for light in lights:
                w.model.light_diffuse[:] = base * light
                images = dict(zip(VIEWS, w.capture(), strict=True))
                size = images["left"].shape[1::-1]
                obs = observe(task, images)
                sel = GeometricSelector().select(task, None, observation=obs)
                ref = exact_semantic(task, fine, size, supersample=SUPERSAMPLE)
                ref1 = exact_semantic(task, seg, size)
                for v in VIEWS:
                    row = {"pair": name, "trial": trial, "light": light, "view": v}
                    for o in ("peg", "hole"):
                        p = sel.point(o, v)
                        true_px = truth.peg_px[v] if o == "peg" else truth.hole_px[v]
                        row[f"iou_{o}"] = iou(obs[v].masks[o].mask, seg[v][o])
                        row[f"{o}_vs_exact_px"] = float(np.hypot(*(p - ref[v][o])))
                        row[f"{o}_vs_exact1x_px"] = float(np.hypot(*(p - ref1[v][o])))
                        row[f"{o}_vs_true_px"] = float(np.hypot(*(p - true_px)))
                        row[f"exact_{o}_vs_true_px"] = float(np.hypot(*(ref[v][o] - true_px)))
                        row[f"n_candidates_{o}"] = len(obs[v].candidates[o])
                    rows.append(row)
            w.model.light_diffuse[:] = base
    return rows


def timings(n):
    import sim.world as sw

    task = Task.from_yaml(ROOT / "tasks" / "cylinder.yaml")
    w = sw.open_world(task, seed=1, trial=1)
    images = dict(zip(VIEWS, w.capture(), strict=True))
    obs = observe(task, images)
    sel = GeometricSelector().select(task, None, observation=obs)
    st = task.perception
    img = images["left"]
    seg = segment(img, st)
    out = {
        "segmentation_ms_per_view": timeit(lambda: segment(img, st), n),
        "akaze_ms_per_view": timeit(
            lambda: [object_candidates(img, seg[o].mask, st) for o in ("peg", "hole")], n
        ),
        "observe_ms_per_pair": timeit(lambda: observe(task, images), max(3, n // 5)),
        "geometric_select_ms": timeit(
            lambda: GeometricSelector().select(task, None, observation=obs), n
        ),
    }
    # LK on the selection's point set (chosen point + supporting candidates, both objects)
    lk = LKTracker(st)
    w.command_joint_velocity(np.array([0.05, 0, 0, 0, 0, 0]))
    w.tick()
    nxt = dict(zip(VIEWS, w.capture(), strict=True))
    g0 = {v: to_gray(images[v]) for v in VIEWS}
    g1 = {v: to_gray(nxt[v]) for v in VIEWS}
    pts = {
        v: np.vstack(
            [
                np.vstack([sel.point(o, v)[None], np.array(getattr(sel, o)[v].chosen.support)])
                for o in ("peg", "hole")
            ]
        )
        for v in VIEWS
    }
    out["lk_points_per_view"] = int(len(pts["left"]))
    out["lk_ms_per_pair"] = timeit(lambda: [lk.track(g0[v], g1[v], pts[v]) for v in VIEWS], n)
    out["lk_with_gray_ms_per_pair"] = timeit(
        lambda: [lk.track(to_gray(images[v]), to_gray(nxt[v]), pts[v]) for v in VIEWS], n
    )
    planes = {v: obs[v].plane for v in VIEWS}

    def tracker_update(mode):
        tr = StereoTracker(task, sel, images, mode=mode, planes=planes)
        return lambda: (tr.update(nxt), tr.update(images))

    out["tracker_lk_ms_per_pair"] = timeit(tracker_update("lk"), n) / 2
    out["tracker_reanchor_ms_per_pair"] = timeit(tracker_update("reanchor"), n) / 2
    return out


def servo_runs(seconds, seg_every):
    import sim.world as sw

    runs = []
    for name in PAIRS:
        task = Task.from_yaml(ROOT / "tasks" / f"{name}.yaml")
        for mode in ("lk", "reanchor"):
            w = sw.open_world(task, seed=1, trial=1)
            images = dict(zip(VIEWS, w.capture(), strict=True))
            obs = observe(task, images)
            sel = GeometricSelector().select(task, None, observation=obs)
            planes = {v: obs[v].plane for v in VIEWS}
            tr = StereoTracker(task, sel, images, mode=mode, planes=planes)
            fine0 = {v: w.segmentation(v, supersample=SUPERSAMPLE) for v in VIEWS}
            ref_planes = exact_planes(task, fine0, supersample=SUPERSAMPLE)
            err_exact, err_true, hole_err, times, status = [], [], [], [], {}
            frames = servo_frames(w, seconds, seg_every=seg_every, supersample=SUPERSAMPLE)
            for _k, imgs, seg, truth in frames:
                t0 = time.perf_counter()
                states = tr.update(imgs)
                times.append(1e3 * (time.perf_counter() - t0))
                for v in VIEWS:
                    for o in ("peg", "hole"):
                        s = states[v][o].status
                        status[f"{o}:{s}"] = status.get(f"{o}:{s}", 0) + 1
                    err_true.append(float(np.hypot(*(tr.uv[v]["peg"] - truth.peg_px[v]))))
                    hole_err.append(float(np.hypot(*(tr.uv[v]["hole"] - truth.hole_px[v]))))
                if seg is not None:
                    try:
                        ref = exact_semantic(
                            task, seg, (640, 480), supersample=SUPERSAMPLE, planes=ref_planes
                        )
                    except Exception:  # noqa: BLE001 - exact reference not measurable
                        continue
                    for v in VIEWS:
                        err_exact.append(float(np.hypot(*(tr.uv[v]["peg"] - ref[v]["peg"]))))
            runs.append(
                {
                    "pair": name,
                    "mode": mode,
                    "frames": len(times),
                    "peg_vs_exact_px": stats(err_exact),
                    "peg_vs_exact_final_px": err_exact[-1] if err_exact else None,
                    "peg_vs_true_px": stats(err_true),
                    "peg_vs_true_final_px": err_true[-1],
                    "hole_vs_true_px": stats(hole_err),
                    "update_ms_per_pair": stats(times),
                    "losses": tr.losses,
                    "status_counts": status,
                }
            )
    return runs


def summarize(rows):
    out = {}
    for name in PAIRS:
        r = [x for x in rows if x["pair"] == name]
        out[name] = {
            "min_iou_peg": min(x["iou_peg"] for x in r),
            "min_iou_hole": min(x["iou_hole"] for x in r),
            "peg_vs_exact_px": stats([x["peg_vs_exact_px"] for x in r]),
            "peg_vs_exact1x_px": stats([x["peg_vs_exact1x_px"] for x in r]),
            "hole_vs_exact_px": stats([x["hole_vs_exact_px"] for x in r]),
            "exact_peg_vs_true_px": stats([x["exact_peg_vs_true_px"] for x in r]),
            "peg_vs_true_px": stats([x["peg_vs_true_px"] for x in r]),
            "hole_vs_true_px": stats([x["hole_vs_true_px"] for x in r]),
            "candidates_peg_range": [
                min(x["n_candidates_peg"] for x in r),
                max(x["n_candidates_peg"] for x in r),
            ],
            "candidates_hole_range": [
                min(x["n_candidates_hole"] for x in r),
                max(x["n_candidates_hole"] for x in r),
            ],
        }
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the figures to this JSON file")
    ap.add_argument("--quick", action="store_true", help="1 trial, 1 lighting, 3 s runs")
    args = ap.parse_args(argv)
    trials = (1,) if args.quick else (1, 2, 3)
    lights = (1.0,) if args.quick else LIGHTS
    seconds = 3.0 if args.quick else 10.0

    t0 = time.time()
    rows = static_sweep(trials, lights)
    summ = summarize(rows)
    tim = timings(10 if args.quick else 30)
    runs = servo_runs(seconds, seg_every=5)

    print(
        f"\nPerception on the simulated world, 640x480, {len(rows)} views "
        f"({len(trials)} trials x {len(lights)} lightings x 3 pairs x 2 views)\n"
    )
    print(
        f"{'pair':9} {'IoU peg':>8} {'IoU hole':>8} | {'peg vs exact (med/max)':>22} "
        f"{'(1x)':>10} {'hole vs exact':>14} | {'peg vs true':>12} {'hole vs true':>12} "
        f"{'exact vs true':>13} | cand peg/hole"
    )
    for name, s in summ.items():
        print(
            f"{name:9} {s['min_iou_peg']:8.3f} {s['min_iou_hole']:8.3f} | "
            f"{s['peg_vs_exact_px']['median']:10.2f} / {s['peg_vs_exact_px']['max']:5.2f} px "
            f"{s['peg_vs_exact1x_px']['median']:5.2f}/{s['peg_vs_exact1x_px']['max']:4.2f} "
            f"{s['hole_vs_exact_px']['median']:9.2f}/{s['hole_vs_exact_px']['max']:4.2f} | "
            f"{s['peg_vs_true_px']['median']:7.2f}/{s['peg_vs_true_px']['max']:4.2f} "
            f"{s['hole_vs_true_px']['median']:7.2f}/{s['hole_vs_true_px']['max']:4.2f} "
            f"{s['exact_peg_vs_true_px']['median']:8.2f}/{s['exact_peg_vs_true_px']['max']:4.2f} | "
            f"{s['candidates_peg_range']}/{s['candidates_hole_range']}"
        )
    print(
        f"(IoU: minimum over views; errors in px: median/max; 'exact' = same semantic point "
        f"on MuJoCo's segmentation render at {SUPERSAMPLE}x resolution ('1x': at the image's "
        "own, whose binary pixels alone move the point by a few tenths), 'true' = projection "
        "of the 3D point; 'exact vs true' = the definition's own error)\n"
    )
    print("Per-frame times [ms]:")
    for k, v in tim.items():
        print(f"  {k:32} {v:8.2f}")
    print(
        f"\n{seconds:g} s servo runs (trial 1), peg point error [px] vs the per-frame semantic "
        f"point on the exact segmentation render ({SUPERSAMPLE}x):"
    )
    print(
        f"{'pair':9} {'mode':9} {'median':>7} {'p90':>6} {'max':>6} {'final':>6} | "
        f"{'vs true med/max':>15} | {'ms/pair med':>11} | losses  statuses"
    )
    for r in runs:
        e = r["peg_vs_exact_px"]
        print(
            f"{r['pair']:9} {r['mode']:9} {e['median']:7.2f} {e['p90']:6.2f} {e['max']:6.2f} "
            f"{r['peg_vs_exact_final_px']:6.2f} | {r['peg_vs_true_px']['median']:6.2f} / "
            f"{r['peg_vs_true_px']['max']:5.2f} | {r['update_ms_per_pair']['median']:11.2f} | "
            f"{r['losses']:6d}  {r['status_counts']}"
        )
    print(f"\n(total {time.time() - t0:.0f} s)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(
            json.dumps(
                {"views": rows, "summary": summ, "timings_ms": tim, "servo_runs": runs},
                indent=2,
            )
        )
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
