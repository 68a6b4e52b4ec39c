"""Kinematic stereo servo benchmark: 100 seeds, adaptive vs calibrated (and variants).

The point-mass stereo simulation of qpservo/testing/kinsim.py (two random cameras 0.4 m
apart, 0.1 px Gaussian noise, initial guess off by 30 % focal length, 15 deg rotation,
10 cm translation): approach with the relation rows kept (target 4 px inside the
boundary), then alignment. Reports, per variant: final true pixel error per view, the
largest approach-relation violation, the final relative error of M_hat (up to scale),
the convergence time of the alignment phase (< 0.3 px in both views, for good).

    .venv/bin/python benchmarks/servo_bench.py [--seeds 100] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from qpservo.settings.controller import ControllerSettings, EstimatorSettings  # noqa: E402
from qpservo.testing import kinsim  # noqa: E402

VARIANTS = {
    "adaptive (rls, default)": (ControllerSettings(), {}),
    "adaptive (rls) + 2 s excitation": (ControllerSettings(), {"excite_s": 2.0}),
    "adaptive (gradient)": (ControllerSettings(estimator=EstimatorSettings(method="gradient")), {}),
    "fixed nominal guess (no estimation)": (
        ControllerSettings(estimator=EstimatorSettings(method="none")),
        {},
    ),
    "adaptive, eq. 21 transpose metric": (ControllerSettings(law_metric="transpose"), {}),
    "calibrated IBVS (true M)": (ControllerSettings(), {"calibrated": True}),
    "adaptive, target 0.5 px inside boundary": (ControllerSettings(), {"inside_px": 0.5}),
    "calibrated, target 0.5 px inside boundary": (
        ControllerSettings(),
        {"calibrated": True, "inside_px": 0.5},
    ),
    # the approach target 10 px OUTSIDE the region: the barrier must stop the point on the
    # boundary ('ok' cannot hold here; read 'viol max' and 'barrier act')
    "adaptive, target 10 px outside (barrier)": (ControllerSettings(), {"inside_px": -10.0}),
}


def summarise(results) -> dict:
    fin = np.array([[r.final_err_px["left"], r.final_err_px["right"]] for r in results])
    app = np.array([[r.approach_err_px["left"], r.approach_err_px["right"]] for r in results])
    viol = np.array([r.max_violation_px for r in results])
    mre = np.array([[r.M_rel_err["left"], r.M_rel_err["right"]] for r in results])
    m0 = np.array([[r.M0_rel_err["left"], r.M0_rel_err["right"]] for r in results])
    tc = np.array([r.converge_time_s for r in results])
    ok = (fin.max(axis=1) < 0.3) & (app.max(axis=1) < 0.3) & (viol <= 0.5)
    conv = tc[np.isfinite(tc)]
    return {
        "seeds": len(results),
        "success": int(ok.sum()),
        "final_err_px_left_median": float(np.median(fin[:, 0])),
        "final_err_px_right_median": float(np.median(fin[:, 1])),
        "final_err_px_max": float(fin.max()),
        "approach_err_px_max": float(app.max()),
        "max_approach_violation_px": float(viol.max()),
        "M_rel_err_initial_median": float(np.median(m0)),
        "M_rel_err_final_median": float(np.median(mre)),
        "M_rel_err_final_max": float(mre.max()),
        "converge_time_s_median": float(np.median(conv)) if conv.size else None,
        "converge_time_s_max": float(conv.max()) if conv.size else None,
        "not_converged": int((~np.isfinite(tc)).sum()),
        "seeds_with_relation_active": int(sum(r.relation_active_ticks > 0 for r in results)),
        "tick_us_median": float(np.median(np.concatenate([r.tick_us for r in results]))),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--variants", nargs="*", default=None, help="subset of variant names")
    args = ap.parse_args(argv)
    out = {}
    names = args.variants or list(VARIANTS)
    for name in names:
        settings, kw = VARIANTS[name]
        t0 = time.perf_counter()
        res = [kinsim.run(seed, settings, **kw) for seed in range(args.seeds)]
        out[name] = summarise(res)
        out[name]["wall_s"] = time.perf_counter() - t0
        print(f"done {name} ({out[name]['wall_s']:.0f} s)", flush=True)
    hdr = (
        f"{'variant':38s} {'ok':>7s} {'err L/R med px':>15s} {'err max':>8s} {'viol max':>8s} "
        f"{'M err 0->final med (max)':>25s} {'t_conv med/max s':>17s} {'barrier act':>11s}"
    )
    print("\n" + hdr)
    for name, r in out.items():
        tc = (
            f"{r['converge_time_s_median']:.1f}/{r['converge_time_s_max']:.1f}"
            if r["converge_time_s_median"] is not None
            else "-"
        )
        print(
            f"{name:38s} {r['success']:3d}/{r['seeds']:<3d} "
            f"{r['final_err_px_left_median']:7.3f}/{r['final_err_px_right_median']:<7.3f} "
            f"{r['final_err_px_max']:8.3f} {r['max_approach_violation_px']:8.3f} "
            f"{r['M_rel_err_initial_median']:9.3f} -> {r['M_rel_err_final_median']:.4f} "
            f"({r['M_rel_err_final_max']:.4f}) "
            f"{tc:>17s} {r['seeds_with_relation_active']:>11d}"
        )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
