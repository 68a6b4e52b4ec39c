"""QP and controller-tick timing on the real problem size (UR3e, 6 joints, stereo).

Runs the UR3e closed loop (Pinocchio model, ideal velocity tracking, two cameras from a
30 % / 15 deg / 10 cm wrong guess, the approach relation of the cylinder task, then the
alignment target) with the default solver, records every tick's full time (estimation +
nominal law + QP build + solve) and every built QP; then solves the recorded QPs again with
every backend (direct daqp / quadprog / persistent OSQP, and every solver qpsolvers finds)
and reports the solve-time median / p99 and the largest hard-row violation.

    .venv/bin/python benchmarks/qp_bench.py [--ticks 600] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from qpservo.control.servo import StereoServo  # noqa: E402
from qpservo.model.camera import look_at, perturbed, project  # noqa: E402
from qpservo.model.kinematics import RobotModel  # noqa: E402
from qpservo.phases.machine import PhaseMachine, PhaseSpec  # noqa: E402
from qpservo.qp import make_solver  # noqa: E402
from qpservo.settings.controller import ControllerSettings  # noqa: E402

SIDES = ("left", "right")
ACCURACY = 1e-6


def ur3e_loop(ticks: int, solver: str, seed: int = 0):
    import relations

    urdf = ROOT / "sim" / "assets" / "ur3e.urdf"
    true_model = RobotModel.from_urdf(urdf, point_offset=(0, 0, 0.17))
    model = RobotModel.from_urdf(urdf, point_offset=(0, 0, 0.175))
    q = np.array([0.0, -1.9, 1.9, -1.57, -1.57, 0.0])
    hole = np.array([-0.30, -0.22, 0.0])
    away = np.array([-0.7, -0.5, 0.6])
    away /= np.linalg.norm(away)
    side = np.cross([0, 0, 1.0], away)
    side /= np.linalg.norm(side)
    cams = {
        s: look_at(hole + 0.9 * away + g * 0.2 * side, hole + [0, 0, 0.08], f_px=700)
        for s, g in (("left", 1), ("right", -1))
    }
    Mt = {s: c.M for s, c in cams.items()}
    nominal = {s: perturbed(cams[s], seed=seed + k).M for k, s in enumerate(SIDES)}
    settings = ControllerSettings(solver=solver, max_speed_m_s=0.08)
    servo = StereoServo(model, nominal["left"], nominal["right"], settings)
    params = {"delta": 40, "lateral": 60, "hover": 15}
    approach = relations.compile("|u_peg - u_hole| < lateral and v_peg < v_hole - delta", params)
    align = relations.compile(
        "|u_peg - u_hole| < lateral and u_peg = u_hole and v_peg = v_hole - hover", params
    )
    machine = PhaseMachine(
        [
            PhaseSpec.from_compiled("approach", "approach", approach, tolerance_px=1.0),
            PhaseSpec.from_compiled(
                "alignment", "alignment", align, tolerance_px=0.3, timeout_s=1e9
            ),
        ],
        settings,
    )
    rng = np.random.default_rng(seed)
    yh = {s: project(Mt[s], hole) for s in SIDES}
    dt = 1 / 30
    records, problems = [], []
    for k in range(ticks):
        pt = true_model.point(q)
        y = {s: project(Mt[s], pt) + rng.normal(scale=0.1, size=2) for s in SIDES}
        yhm = {s: yh[s] + rng.normal(scale=0.1, size=2) for s in SIDES}
        goal = machine.step(k * dt, model.point(q), y, yhm, servo.estimates())
        qd, rec = servo.tick(q, y, yhm, goal, dt)
        records.append(rec)
        problems.append(servo.last_problem)
        q = q + dt * qd
    return records, problems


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
    ur3e_loop(30, default)  # warm-up (imports, caches)
    recs, problems = ur3e_loop(args.ticks, default)
    tick = np.array([r.tick_time_s for r in recs]) * 1e6
    build = np.array([r.build_time_s for r in recs]) * 1e6
    wrapped = np.array([r.solve_time_s for r in recs]) * 1e6  # solve() incl. checks
    sizes = {(P.n, P.G.shape[0], P.A.shape[0]) for P in problems}
    statuses = {}
    for r in recs:
        statuses[r.status] = statuses.get(r.status, 0) + 1
    res = {
        "tick_us_median": float(np.median(tick)),
        "tick_us_p99": float(np.percentile(tick, 99)),
        "build_us_median": float(np.median(build)),
        "solve_in_tick_us_median": float(np.median(wrapped)),
        "ticks": args.ticks,
        "tick_statuses": statuses,
        "problem_sizes": sorted([list(s) for s in sizes]),
        "accuracy_bound": ACCURACY,
        "solvers": {},
    }
    print(f"UR3e loop: {args.ticks} ticks, QP sizes (n, inequalities, equalities) {sorted(sizes)}")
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
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
