"""True vs tracked semantic points (peg bottom-face centre, hole top centre), per view.

    MUJOCO_GL=egl .venv/bin/python benchmarks/true_sse_bench.py [--seeds 3] [--episodes 30]
        [--light-episodes 10] [--tolerance-px 0.2] [--json out.json]

(a) Static: the three peg/hole pairs, trials 1-3 and ``--seeds`` random draws each, the
peg hovering where alignment ends (30 px above the hole point, a seeded lateral offset of
up to 3 mm; ``qpservo.testing.rim_views``), every light scaled by 0.5, 1.0 and 1.6: both
points measured as the tracker re-anchors them, against the true projections of the 3D
points. (b) Episodes (adaptive, geometric selector): ``--episodes`` random starts
(``trial=None``, seeds 9000+k, the pairs in turn) at light 1.0 and ``--light-episodes``
each at 0.5 and 1.6, alignment's ``tolerance_px`` set to ``--tolerance-px`` so that the
steady state is reached (main's phase logic stops at the tolerance): the report's true
SSE per view and the points' errors over alignment's last dwell window
(``qpservo.testing.point_truth``). Prints medians, p90 and maxima (the spread), not only
means; ``--episodes 0 --light-episodes 0`` runs the static part alone (about a minute).
(c) The literal alignment target ``v_peg = v_hole - hover`` in both views against the true
cameras (closed form, no rendering): trials 1-3 and ``--consistency-seeds`` random starts,
the residual per view of the 3-D point that best explains it (DLT), i.e. the true SSE no
controller can go below when measured against the literal target; the report's
``true_sse_px`` is measured against that point's reprojection instead
(``phases.targets.stereo_consistent``), ``true_sse_literal_px`` against the literal one.
``--only-consistency`` runs (c) alone (seconds).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from perception_bench import stats  # noqa: E402
from seg_light_bench import LIGHTS, PAIRS, VIEWS  # noqa: E402

from qpservo.run.runner import EpisodeOptions  # noqa: E402
from qpservo.task.spec import Task  # noqa: E402
from qpservo.testing.point_truth import run_recorded  # noqa: E402
from qpservo.testing.rim_views import rim_view, tracked_points  # noqa: E402

TARGET_PX = 0.3  # the bound on the true SSE per view


def _task(pair: str, tolerance_px: float | None = None) -> Task:
    task = Task.from_yaml(ROOT / "tasks" / f"{pair}.yaml")
    if tolerance_px is None:
        return task
    phases = [
        p.model_copy(update={"tolerance_px": tolerance_px}) if p.kind == "alignment" else p
        for p in task.phases
    ]
    return task.model_copy(update={"phases": phases})


def _err(p, true_px) -> list[float] | None:
    return None if p is None else [float(x) for x in np.asarray(p) - true_px]


def static_rows(n_seeds: int) -> list[dict]:
    import sim.world as sw

    rows = []
    for pair in PAIRS:
        task = _task(pair)
        draws = [(t, t) for t in (1, 2, 3)] + [(None, 500 + k) for k in range(n_seeds)]
        for trial, seed in draws:
            for light in LIGHTS:
                with sw.open_world(task, seed=seed, trial=trial) as w:
                    view = rim_view(w, light=light, seed=seed)
                    pts = tracked_points(task, view)
                for v in VIEWS:
                    rows.append(
                        {
                            "pair": pair,
                            "seed": seed,
                            "trial": trial,
                            "light": light,
                            "view": v,
                            "peg_err_px": _err(pts[v]["peg"], view.peg_px[v]),
                            "hole_err_px": _err(pts[v]["hole"], view.hole_px[v]),
                            "hole_held": bool(pts[v]["hole_held"]),
                        }
                    )
    return rows


def episode_rows(n: int, n_light: int, tolerance_px: float) -> list[dict]:
    plan = [(1.0, k) for k in range(n)] + [
        (light, n + k) for light in (0.5, 1.6) for k in range(n_light)
    ]
    rows = []
    for light, k in plan:
        pair, seed = PAIRS[k % len(PAIRS)], 9000 + k
        opts = EpisodeOptions(seed=seed, trial=None, video=False, progress=False, plots=False)
        t0 = time.time()
        rep, log = run_recorded(_task(pair, tolerance_px), opts, light=light)
        idx = log.window("alignment", 0.3, 1 / 30.0)
        row: dict[str, Any] = {
            "pair": pair,
            "seed": seed,
            "light": light,
            "status": rep.get("status"),
            "success": rep.get("success"),
            "sse_px": rep.get("sse_px"),
            "true_sse_px": rep.get("true_sse_px"),
            "true_sse_literal_px": rep.get("true_sse_literal_px"),
            "align_error_mm": rep.get("align_error_mm"),
            "wall_s": time.time() - t0,
        }
        for o in ("peg", "hole"):
            got, true = log.arrays(o), log.arrays(f"true_{o}")
            row[f"{o}_err_px"] = {
                v: (got[v][idx] - true[v][idx]).mean(axis=0).tolist() if len(idx) else None
                for v in VIEWS
            }
        rows.append(row)
        print(
            f"  episode {pair:8} seed {seed} light {light}: {row['status']}, true SSE "
            + " / ".join(
                f"{row['true_sse_px'][v]:.2f}" if row["true_sse_px"] else "-" for v in VIEWS
            )
            + f" px ({row['wall_s']:.0f} s)",
            flush=True,
        )
    return rows


def consistency_rows(n_seeds: int, hover_px: float = 30.0) -> list[dict]:
    """(c): per configuration, the literal target's residual [px] per view, the height of
    its best 3-D point above the hole point [mm] and each view's vertical scale [px/mm]."""
    from qpservo.model.camera import project
    from qpservo.phases.targets import stereo_consistent
    from sim.world import open_world

    task = _task("cylinder")  # the cameras and the hole's placement do not depend on the pair
    rows = []
    for trial, seed in [(t, 0) for t in (1, 2, 3)] + [(None, 9000 + k) for k in range(n_seeds)]:
        with open_world(task, seed=seed, trial=trial) as w:
            Ms = {v: w.true_projection(v) for v in VIEWS}
            hp = w.truth().hole_point
        hole = {v: project(Ms[v], hp) for v in VIEWS}
        literal = np.concatenate([hole[v] - [0.0, hover_px] for v in VIEWS])
        cons = stereo_consistent(literal, Ms)
        resid = np.hypot(*(cons - literal).reshape(2, 2).T)
        up = hp + [0.0, 0.0, 1e-3]
        rows.append(
            {
                "trial": trial,
                "seed": seed,
                "residual_px": dict(zip(VIEWS, resid.tolist(), strict=True)),
                "v_px_per_mm": {v: float(hole[v][1] - project(Ms[v], up)[1]) for v in VIEWS},
            }
        )
    return rows


def _print_consistency(rows: list[dict]) -> None:
    print(
        "\n(c) the literal target (30 px above the hole in each view) with the true cameras: "
        "residual of its best 3-D point [px]"
    )
    print(f"{'config':<14} {'left':>6} {'right':>6}   v scale L / R [px/mm]")
    for r in rows:
        name = f"trial {r['trial']}" if r["trial"] else f"seed {r['seed']}"
        res, sc = r["residual_px"], r["v_px_per_mm"]
        print(
            f"{name:<14} {res['left']:6.2f} {res['right']:6.2f}   "
            f"{sc['left']:.3f} / {sc['right']:.3f}"
        )
    allr = [x for r in rows for x in r["residual_px"].values()]
    s = stats(allr)
    print(
        f"all {len(allr)} views: median {s['median']:.2f} / p90 {s['p90']:.2f} / max "
        f"{s['max']:.2f} px; > {TARGET_PX} px in {sum(x > TARGET_PX for x in allr)}"
    )


def _norms(rows: list[dict], key: str) -> list[float]:
    return [float(np.hypot(*r[key])) for r in rows if r[key] is not None]


def summarize_static(rows: list[dict]) -> dict:
    out = {}
    for pair in PAIRS:
        for light in LIGHTS:
            sel = [r for r in rows if r["pair"] == pair and r["light"] == light]
            cell: dict = {"n": len(sel)}
            for o in ("peg", "hole"):
                d = _norms(sel, f"{o}_err_px")
                bias = np.mean([r[f"{o}_err_px"] for r in sel if r[f"{o}_err_px"]], axis=0)
                cell[o] = {**stats(d), "mean_uv": bias.tolist(), "missing": len(sel) - len(d)}
            cell["hole_held"] = sum(r["hole_held"] for r in sel)
            out[f"{pair}@{light}"] = cell
    return out


def summarize_episodes(rows: list[dict]) -> dict:
    out = {}
    for light in sorted({r["light"] for r in rows}):
        sel = [r for r in rows if r["light"] == light]
        sse = [r["true_sse_px"][v] for r in sel if r["true_sse_px"] for v in VIEWS]
        trk = [r["sse_px"][v] for r in sel if r["sse_px"] for v in VIEWS]
        cell: dict = {"n": len(sel), "ok": sum(r["status"] == "ok" for r in sel)}
        cell["success"] = sum(bool(r["success"]) for r in sel)
        lit = [
            r["true_sse_literal_px"][v] for r in sel if r.get("true_sse_literal_px") for v in VIEWS
        ]
        if sse:
            cell["true_sse_px"] = {**stats(sse), "mean": float(np.mean(sse))}
            cell["true_sse_literal_px"] = stats(lit) if lit else None
            cell["within_target"] = f"{sum(x <= TARGET_PX for x in sse)}/{len(sse)}"
            cell["tracked_sse_px"] = stats(trk)
        bias = [
            float(np.hypot(*np.subtract(r["peg_err_px"][v], r["hole_err_px"][v])))
            for r in sel
            for v in VIEWS
            if r["peg_err_px"][v] is not None and r["hole_err_px"][v] is not None
        ]
        cell["point_sse_px"] = stats(bias) if bias else None
        for o in ("peg", "hole"):
            d = [
                float(np.hypot(*r[f"{o}_err_px"][v]))
                for r in sel
                for v in VIEWS
                if r[f"{o}_err_px"][v] is not None
            ]
            cell[f"{o}_err_px"] = stats(d) if d else None
        out[f"x{light}"] = cell
    return out


def _print_static(summ: dict) -> None:
    print("\n(a) static views near the rim: |tracked - true| [px], median / p90 / max (mean du,dv)")
    print(f"{'pair@light':<14} {'n':>3}  {'peg':<36} {'hole':<36} held")
    for k, c in summ.items():
        cells = []
        for o in ("peg", "hole"):
            s = c[o]
            cells.append(
                f"{s['median']:.2f} / {s['p90']:.2f} / {s['max']:.2f} "
                f"({s['mean_uv'][0]:+.2f},{s['mean_uv'][1]:+.2f})"
            )
        print(f"{k:<14} {c['n']:>3}  {cells[0]:<36} {cells[1]:<36} {c['hole_held']}")


def _print_episodes(summ: dict, tol: float) -> None:
    print(
        f"\n(b) episodes (random starts, adaptive, alignment tolerance {tol} px): per view, "
        "median / p90 / max [px]"
    )
    print(
        f"{'light':<6} {'n':>3} {'ok':>3} {'succ':>4}  {'true SSE':<20} {'<=0.3':>6} "
        f"{'mean':>5}  {'literal-target SSE':<20} {'tracked SSE':<20} {'|peg err|':<20} "
        f"{'|hole err|':<20} |peg err - hole err|"
    )
    for k, c in summ.items():
        if "true_sse_px" not in c:
            print(f"{k:<6} {c['n']:>3} {c['ok']:>3} {c['success']:>4}  (no alignment)")
            continue

        def f(s):
            return "-" if s is None else f"{s['median']:.2f} / {s['p90']:.2f} / {s['max']:.2f}"

        print(
            f"{k:<6} {c['n']:>3} {c['ok']:>3} {c['success']:>4}  {f(c['true_sse_px']):<20} "
            f"{c['within_target']:>6} {c['true_sse_px']['mean']:5.2f}  "
            f"{f(c.get('true_sse_literal_px')):<20} {f(c['tracked_sse_px']):<20} "
            f"{f(c['peg_err_px']):<20} {f(c['hole_err_px']):<20} "
            f"{f(c['point_sse_px'])}"
        )
    print(
        "(|peg err - hole err|: the true SSE the two points' errors leave once the tracked "
        "error is zero, i.e. perception's share)"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="static: random draws per pair")
    ap.add_argument("--episodes", type=int, default=30, help="random-start episodes at x1.0")
    ap.add_argument("--light-episodes", type=int, default=10, help="episodes at x0.5 and x1.6")
    ap.add_argument("--tolerance-px", type=float, default=0.2)
    ap.add_argument("--consistency-seeds", type=int, default=10, help="(c): random starts")
    ap.add_argument("--only-consistency", action="store_true", help="run (c) alone")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    t0 = time.time()
    crows = consistency_rows(args.consistency_seeds)
    _print_consistency(crows)
    if args.only_consistency:
        if args.json:
            Path(args.json).write_text(json.dumps({"consistency": crows}, indent=1) + "\n")
        return 0
    srows = static_rows(args.seeds)
    ssum = summarize_static(srows)
    _print_static(ssum)
    erows = episode_rows(args.episodes, args.light_episodes, args.tolerance_px)
    esum = summarize_episodes(erows) if erows else {}
    if erows:
        _print_episodes(esum, args.tolerance_px)
    print(f"\n(total {time.time() - t0:.0f} s)")
    if args.json:
        out = {
            "static": {"summary": ssum, "rows": srows},
            "episodes": {"summary": esum, "rows": erows},
            "consistency": crows,
        }
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
