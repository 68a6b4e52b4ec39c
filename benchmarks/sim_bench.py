"""Simulator figures: physics rate, stereo render time, closed-loop real-time factor.

    MUJOCO_GL=egl .venv/bin/python benchmarks/sim_bench.py [--task tasks/cylinder.yaml]
        [--json PATH] [--seconds 3] [--physics-only]

``--physics-only`` skips rendering and the closed loop; the physics figures include the
peg resting in the bore against a wall (the contacts of a tight insertion).

Prints a table and writes the same figures as JSON with ``--json``. Everything is
measured here on this machine; nothing is copied.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from qpservo.model.kinematics import RobotModel  # noqa: E402
from qpservo.task.spec import Task  # noqa: E402
from sim.world import open_world  # noqa: E402


def _physics(task: Task, seconds: float) -> dict:
    w = open_world(task, trial=1, randomize=False)
    m, d = w.model, w.data
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        mujoco.mj_step(m, d, 100)
        n += 100
    raw = n / (time.perf_counter() - t0)
    # through the world: servo reference update + contact monitor in Python each step
    w.reset(0, 1)
    w.command_joint_velocity(np.array([0.05, -0.05, 0.05, 0.05, -0.05, 0.05]))
    ticks = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        w.tick()
        ticks += 1
    dt = time.perf_counter() - t0
    steps = ticks * round(w.control_period_s / w.physics_dt)
    return {
        "physics_hz": 1.0 / w.physics_dt,
        "mj_step_per_s": raw,
        "world_steps_per_s": steps / dt,
        "physics_only_rtf": ticks * w.control_period_s / dt,
        "bodies": m.nbody,
        "geoms": m.ngeom,
    }


def _physics_in_bore(task: Task, seconds: float) -> dict:
    """Raw mj_step rate with the released peg in the bore, 20 mm below the rim, its side
    0.1 mm from a wall box (inside the walls' contact margin) and resting on the floor."""
    w = open_world(task, trial=1, randomize=False)
    m, d = w.model, w.data
    off = w.clearance_m - 1e-4
    Rh = d.xmat[w.ids.fixture_body].reshape(3, 3)
    w.place_peg(w.truth().hole_point + Rh @ np.array([off, 0.0, -0.02]))
    mujoco.mj_step(m, d, 300)  # fall onto the floor
    n, contacts = 0, []
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        mujoco.mj_step(m, d, 100)
        n += 100
        contacts.append(d.ncon)
    rate = n / (time.perf_counter() - t0)
    w.close()
    return {"mj_step_per_s_peg_in_bore": rate, "contacts_peg_in_bore": float(np.mean(contacts))}


def _with(task: Task, **scene) -> Task:
    return task.model_copy(update={"scene": task.scene.model_copy(update=scene)})


def _render(task: Task, size: tuple[int, int], reps: int, *, shadows: bool, samples: int) -> dict:
    t = _with(task, shadows=shadows, render_samples=samples)
    w = open_world(t, trial=1, randomize=False, image_size=size)
    t0 = time.perf_counter()
    w.capture()  # first frame: context + buffers
    first = time.perf_counter() - t0
    times = []
    for _ in range(reps):
        w.tick()
        t0 = time.perf_counter()
        w.capture()
        times.append(time.perf_counter() - t0)
    seg = []
    for _ in range(max(2, reps // 4)):
        t0 = time.perf_counter()
        w.segmentation("left")
        seg.append(time.perf_counter() - t0)
    w.close()
    return {
        "size": f"{size[0]}x{size[1]}",
        "shadows": shadows,
        "msaa_samples": samples,
        "first_pair_ms": first * 1e3,
        "pair_ms_median": statistics.median(times) * 1e3,
        "pair_ms_p90": float(np.percentile(times, 90)) * 1e3,
        "segmentation_view_ms": statistics.median(seg) * 1e3,
    }


def _closed_loop(task: Task, size: tuple[int, int], seconds: float, samples: int) -> dict:
    """30 Hz loop: capture both views, a resolved-rate step on the true peg point (a stand-in
    for the controller's compute), command, tick. RTF = simulated time / wall time."""
    w = open_world(_with(task, render_samples=samples), seed=0, trial=1, image_size=size)
    model = RobotModel.from_urdf(
        w.urdf_path, point_offset=tuple(map(float, w.peg_point_offset_guess))
    )
    target = w.truth().hole_point + np.array([0.0, 0.0, 0.03])
    ticks = 0
    t_render = 0.0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        r0 = time.perf_counter()
        w.capture()
        t_render += time.perf_counter() - r0
        q = w.joint_positions()
        v = np.clip(2.0 * (target - model.point(q)), -0.05, 0.05)
        A = np.vstack([model.point_jacobian(q), model.frame_jacobian(q)[3:]])
        w.command_joint_velocity(np.linalg.solve(A, np.r_[v, 0, 0, 0]))
        w.tick()
        ticks += 1
    wall = time.perf_counter() - t0
    w.close()
    return {
        "size": f"{size[0]}x{size[1]}",
        "msaa_samples": samples,
        "control_hz": 1.0 / w.control_period_s,
        "ticks": ticks,
        "rtf": ticks * w.control_period_s / wall,
        "render_share": t_render / wall,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="tasks/cylinder.yaml")
    ap.add_argument("--json", default=None, metavar="PATH")
    ap.add_argument("--seconds", type=float, default=3.0, help="duration of each timed loop")
    ap.add_argument("--reps", type=int, default=40, help="stereo pairs rendered per size")
    ap.add_argument("--physics-only", action="store_true", help="no rendering, no closed loop")
    args = ap.parse_args(argv)
    task = Task.from_yaml(args.task)
    load0 = os.getloadavg()[0]  # other jobs on the machine skew every figure

    phys = {**_physics(task, args.seconds), **_physics_in_bore(task, args.seconds)}
    default_samples = task.scene.render_samples
    renders, loops = [], []
    if not args.physics_only:
        renders = [
            _render(task, size, args.reps, shadows=False, samples=n)
            for n in sorted({default_samples, 0}, reverse=True)
            for size in ((640, 480), (320, 240))
        ]
        renders.append(_render(task, (640, 480), max(5, args.reps // 4), shadows=True, samples=4))
        loops = [
            _closed_loop(task, size, args.seconds, n)
            for n in sorted({default_samples, 0}, reverse=True)
            for size in ((640, 480), (320, 240))
        ]
    result = {
        "task": task.name,
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "loadavg_1min_start": load0,
            "loadavg_1min_end": os.getloadavg()[0],
        },
        "mujoco": mujoco.__version__,
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
        "physics": phys,
        "render": renders,
        "closed_loop": loops,
    }

    print(
        f"sim_bench  task={task.name}  mujoco {mujoco.__version__}  MUJOCO_GL={result['mujoco_gl']}"
    )
    m = result["machine"]
    print(
        f"  machine: {m['cpus']} CPUs, load average {m['loadavg_1min_start']:.2f} at start, "
        f"{m['loadavg_1min_end']:.2f} at end"
    )
    print(
        f"  model: {phys['bodies']} bodies, {phys['geoms']} geoms, "
        f"physics {phys['physics_hz']:.0f} Hz"
    )
    print(f"  {'physics: raw mj_step':38s} {phys['mj_step_per_s']:10.0f} steps/s")
    print(
        f"  {'physics: World.tick (servo + monitor)':38s} {phys['world_steps_per_s']:10.0f} steps/s"
    )
    print(f"  {'physics only, real-time factor':38s} {phys['physics_only_rtf']:10.1f} x")
    print(
        f"  {'physics: raw mj_step, peg in the bore':38s} "
        f"{phys['mj_step_per_s_peg_in_bore']:10.0f} steps/s "
        f"({phys['contacts_peg_in_bore']:.1f} contacts)"
    )
    print(
        f"  {'render (stereo pair)':20s} {'msaa':>5s} {'shadows':>8s} {'median ms':>10s} "
        f"{'p90 ms':>8s} {'first ms':>9s} {'seg/view ms':>11s}"
    )
    for r in renders:
        print(
            f"  {r['size']:20s} {r['msaa_samples']:5d} {str(r['shadows']):>8s} "
            f"{r['pair_ms_median']:10.1f} {r['pair_ms_p90']:8.1f} {r['first_pair_ms']:9.1f} "
            f"{r['segmentation_view_ms']:11.1f}"
        )
    print(f"  {'30 Hz loop + render':20s} {'msaa':>5s} {'RTF':>8s} {'render share':>13s}")
    for lp in loops:
        print(
            f"  {lp['size']:20s} {lp['msaa_samples']:5d} {lp['rtf']:8.2f} "
            f"{lp['render_share']:13.0%}"
        )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(result, f, indent=2)
        print(f"  wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
