"""QP and controller-tick timing on the real problem size (UR3e, 6 joints, stereo).

Runs the UR3e closed loop of :mod:`qpservo.testing.ur3e_loop` (Pinocchio model, ideal
velocity tracking, two cameras from a 30 % / 15 deg / 10 cm wrong guess, the approach
relation of the cylinder task, then the alignment target) with the default solver, records
every tick's full time (estimation + nominal law + QP build + solve) and every built QP;
checks the commands against the recorded reference (``benchmarks/data``, made before the
tick was sped up); then solves the recorded QPs again with every backend (direct daqp /
quadprog / persistent OSQP, and every solver qpsolvers finds) and reports the solve-time
median / p99 and the largest hard-row violation.

    .venv/bin/python benchmarks/qp_bench.py [--ticks 600] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from qpservo.qp import make_solver  # noqa: E402
from qpservo.settings.controller import ControllerSettings  # noqa: E402
from qpservo.testing import ur3e_loop  # noqa: E402

URDF = ROOT / "sim" / "assets" / "ur3e.urdf"
REFERENCE = ROOT / "benchmarks" / "data" / "ur3e_loop_qd_reference.npy"  # qd before the speed-up
ACCURACY = 1e-6


def ur3e_loop_records(ticks: int, solver: str, seed: int = 0):
    rec = ur3e_loop.record(URDF, ticks, solver=solver, seed=seed)
    return rec.records, rec.problems


def backends():
    import qpsolvers

    names = ["daqp", "quadprog", "osqp"] + [f"qpsolvers:{n}" for n in qpsolvers.available_solvers]
    out = []
    for n in names:
        try:
            out.append((n, make_solver(n)))
        except (ValueError, ImportError) as exc:
            print(f"skip {n}: {exc}")
    return out


def time_solver(solver, problems):
    times, viol, fails = [], 0.0, 0
    for P in problems:
        t0 = time.perf_counter()
        x, _ = solver.solve(P.H, P.c, P.G, P.h, P.A, P.b, P.lb, P.ub)
        times.append(time.perf_counter() - t0)
        if x is None:
            fails += 1
        else:
            viol = max(viol, P.max_violation(x))
    t = np.asarray(times) * 1e6
    return float(np.median(t)), float(np.percentile(t, 99)), viol, fails


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=600)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    default = ControllerSettings().solver
    ur3e_loop_records(30, default)  # warm-up (imports, caches)
    recs, problems = ur3e_loop_records(args.ticks, default)
    qd = np.array([r.qd for r in recs])
    ref = np.load(REFERENCE)
    k = min(len(ref), len(qd))
    qd_diff = float(np.abs(qd[:k] - ref[:k]).max())
    tick = np.array([r.tick_time_s for r in recs]) * 1e6
    build = np.array([r.build_time_s for r in recs]) * 1e6
    wrapped = np.array([r.solve_time_s for r in recs]) * 1e6  # solve() incl. checks
    sizes = {(P.n, P.G.shape[0], P.A.shape[0]) for P in problems}
    statuses = {}
    for r in recs:
        statuses[r.status] = statuses.get(r.status, 0) + 1
    res = {
        "load_average": os.getloadavg()[0],
        "tick_us_median": float(np.median(tick)),
        "tick_us_p99": float(np.percentile(tick, 99)),
        "build_us_median": float(np.median(build)),
        "solve_in_tick_us_median": float(np.median(wrapped)),
        "ticks": args.ticks,
        "qd_max_abs_diff_vs_reference": qd_diff,
        "tick_statuses": statuses,
        "problem_sizes": sorted([list(s) for s in sizes]),
        "accuracy_bound": ACCURACY,
        "solvers": {},
    }
    print(f"UR3e loop: {args.ticks} ticks, QP sizes (n, inequalities, equalities) {sorted(sizes)}")
    print(f"load average {res['load_average']:.2f} on {os.cpu_count()} cores")
    print(f"statuses {statuses}")
    print(f"{'solver':22s} {'median us':>10s} {'p99 us':>10s} {'max viol':>10s} {'fails':>6s}")
    for name, solver in backends():
        for P in problems[:20]:  # warm-up
            solver.solve(P.H, P.c, P.G, P.h, P.A, P.b, P.lb, P.ub)
        med, p99, viol, fails = time_solver(solver, problems)
        res["solvers"][name] = {
            "solve_us_median": med,
            "solve_us_p99": p99,
            "max_violation": viol,
            "failures": fails,
        }
        print(f"{name:22s} {med:10.1f} {p99:10.1f} {viol:10.2e} {fails:6d}")
    ok = {
        n: v
        for n, v in res["solvers"].items()
        if v["max_violation"] <= ACCURACY and v["failures"] == 0
    }
    fastest = min(ok, key=lambda n: ok[n]["solve_us_median"]) if ok else None
    res["default_solver"] = default
    res["fastest_accurate_solver"] = fastest
    print(
        f"\nfull tick (estimation + law + QP build + solve, solver {default}): "
        f"median {res['tick_us_median']:.0f} us, p99 {res['tick_us_p99']:.0f} us "
        f"(build median {res['build_us_median']:.0f} us, solve incl. checks "
        f"{res['solve_in_tick_us_median']:.0f} us)"
    )
    print(f"default solver: {default}; fastest meeting the {ACCURACY:g} bound: {fastest}")
    print(f"qd vs the recorded reference ({k} ticks): max |diff| {qd_diff:.2e} rad/s")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
