"""qpservo's whole controller tick beside pink's and mink's ``solve_ik`` on the same UR3e.

One process, interleaved A/B: for each recorded tick of :mod:`qpservo.testing.ur3e_loop`
it times, in turn,

* ``qpservo``: ``StereoServo.tick`` replaying that tick (estimation of both cameras, the
  adaptive law, the QP build and solve, the record);
* ``pink``: ``pink.solve_ik`` with a frame task on ``tool0`` (position and orientation),
  its configuration and velocity limits and a limit adding the same number of extra rows
  (28, the size of qpservo's relation + field-of-view + speed rows), daqp through qpsolvers;
* ``mink``: ``mink.solve_ik`` on the same URDF imported into MuJoCo, the same task, limits
  and 28 extra rows, daqp through qpsolvers;
* ``daqp``: bare ``daqp.solve`` of the QP qpservo built at that tick.

Prints medians, p99 and the ratios; ``--json`` writes ``qpservo_tick_us``, ``pink_us``,
``mink_us``, ``daqp_us``, ``ratio_pink``, ``ratio_mink``. The peers come from the ``bench``
extra (``pip install -e '.[bench]'``).

    .venv/bin/python benchmarks/peers_bench.py [--ticks 600] [--json out.json]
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

from qpservo.testing import ur3e_loop  # noqa: E402

URDF = ROOT / "sim" / "assets" / "ur3e.urdf"
EXTRA_ROWS = 28


def _extra_rows(seed: int = 0) -> np.ndarray:
    """A fixed (28, 6) mix applied to the tick's frame Jacobian, like qpservo's image rows."""
    return np.random.default_rng(seed).normal(size=(EXTRA_ROWS, 6))


def make_pink(q0: np.ndarray, dt: float):
    import pink
    import pinocchio as pin
    from pink.limits import ConfigurationLimit, Limit, VelocityLimit
    from pink.tasks import FrameTask

    robot = pin.RobotWrapper.BuildFromURDF(str(URDF))
    config = pink.Configuration(robot.model, robot.data, q0.copy())
    task = FrameTask("tool0", position_cost=1.0, orientation_cost=1.0)
    target = config.get_transform_frame_to_world("tool0").copy()
    target.translation[2] -= 0.05
    task.set_target(target)
    C = _extra_rows()

    class ExtraRows(Limit):
        def compute_qp_inequalities(self, configuration, dt):
            J = configuration.get_frame_jacobian("tool0")
            return C @ J, np.full(EXTRA_ROWS, 1.0)

    limits = [ConfigurationLimit(robot.model), VelocityLimit(robot.model), ExtraRows()]

    def step(q: np.ndarray) -> np.ndarray:
        config.update(q)
        return pink.solve_ik(config, [task], dt, solver="daqp", limits=limits)

    return step


def make_mink(q0: np.ndarray, dt: float):
    import mink
    import mujoco

    model = mujoco.MjSpec.from_file(str(URDF)).compile()
    config = mink.Configuration(model, q0.copy())
    task = mink.FrameTask("wrist_3_link", "body", position_cost=1.0, orientation_cost=1.0)
    target = config.get_transform_frame_to_world("wrist_3_link", "body")
    task.set_target(target.multiply(mink.SE3.from_translation(np.array([0.0, 0.0, 0.05]))))
    C = _extra_rows()

    class ExtraRows(mink.Limit):
        def compute_qp_inequalities(self, configuration, dt):
            J = configuration.get_frame_jacobian("wrist_3_link", "body")
            return mink.Constraint(G=C @ J, h=np.full(EXTRA_ROWS, 1.0))

    limits = [mink.ConfigurationLimit(model), mink.VelocityLimit(model, _velocity_limits(model))]
    limits.append(ExtraRows())

    def step(q: np.ndarray) -> np.ndarray:
        config.update(q)
        return mink.solve_ik(config, [task], dt, solver="daqp", limits=limits)

    return step


def _velocity_limits(model) -> dict[str, float]:
    import mujoco

    return {
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j): np.pi for j in range(model.njnt)
    }


def _stats(us: np.ndarray) -> dict[str, float]:
    return {"median": float(np.median(us)), "p99": float(np.percentile(us, 99))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=600)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    import daqp

    rec = ur3e_loop.record(URDF, args.ticks)
    dt = ur3e_loop.DT
    q0 = rec.inputs[0].q
    candidates = {"pink": make_pink, "mink": make_mink}
    peers = {}
    for name, make in candidates.items():
        try:
            peers[name] = make(q0, dt)
        except ImportError as exc:
            print(f"skip {name}: {exc} (pip install -e '.[bench]')")
    for _ in range(2):  # warm-up: imports, caches, the solver's first calls
        servo = ur3e_loop.replay(rec)
        for inp in rec.inputs[:30]:
            servo.tick(inp.q, inp.y_peg, inp.y_hole, inp.goal, dt)
            for step in peers.values():
                step(inp.q)
    times: dict[str, list[float]] = {k: [] for k in ("qpservo", *peers, "daqp")}
    servo = ur3e_loop.replay(rec)
    for inp, P in zip(rec.inputs, rec.problems, strict=True):
        t0 = time.perf_counter()
        servo.tick(inp.q, inp.y_peg, inp.y_hole, inp.goal, dt)
        times["qpservo"].append(time.perf_counter() - t0)
        for name, step in peers.items():
            t0 = time.perf_counter()
            step(inp.q)
            times[name].append(time.perf_counter() - t0)
        n, m, k = P.n, P.G.shape[0], P.A.shape[0]
        sense = np.zeros(n + m + k, dtype=np.int32)
        sense[n + m :] = 5
        M = np.concatenate([P.G, P.A])
        up = np.concatenate([P.ub, P.h, P.b])
        lo = np.concatenate([P.lb, np.full(m, -1e30), P.b])
        t0 = time.perf_counter()
        daqp.solve(P.H, P.c, M, up, lo, sense)
        times["daqp"].append(time.perf_counter() - t0)
    stats = {k: _stats(np.asarray(v) * 1e6) for k, v in times.items()}
    load = os.getloadavg()[0]
    print(f"{args.ticks} ticks, interleaved; load average {load:.2f} on {os.cpu_count()} cores")
    print(f"{'':10s} {'median us':>10s} {'p99 us':>10s}")
    for k, v in stats.items():
        print(f"{k:10s} {v['median']:10.1f} {v['p99']:10.1f}")
    res = {
        "ticks": args.ticks,
        "load_average": load,
        "stats_us": stats,
        "qpservo_tick_us": stats["qpservo"]["median"],
        "daqp_us": stats["daqp"]["median"],
    }
    for name in peers:
        res[f"{name}_us"] = stats[name]["median"]
        res[f"ratio_{name}"] = stats["qpservo"]["median"] / stats[name]["median"]
        print(f"qpservo / {name}: {res[f'ratio_{name}']:.2f}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
