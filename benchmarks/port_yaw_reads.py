"""The chain's yaw read at the goal, per lighting regime: the port chain's angle against
the true camera yaw, with the template's angle (``perception.angle: match``) and with the
grey image's (``grey``).

For each regime and seed the port world teaches the goal in the nominal light (as the
episode does), then puts the camera at the desired pose turned by dy about the port's
axis (``--yaws``) and moved ``--lateral-mm`` sideways, renders the frame under the regime
and runs the chain on it (a cold match each frame: the tracker's help left out). The
figure per frame is the chain's alpha change against the taught view plus dy [deg]
(0 = the yaw read right); the truth is the world's camera pose, independent of the chain.

    .venv/bin/python benchmarks/port_yaw_reads.py --lighting all --seeds 1,3 [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MUJOCO_GL", "egl")


def _alpha_deg(obs) -> float:
    m = obs.moments
    return float(np.degrees(0.5 * np.arctan2(2 * m.mu11, m.mu20 - m.mu02)))


def _turn(deg: float, dx_m: float) -> np.ndarray:
    a = np.radians(deg)
    T = np.eye(4)
    T[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    T[0, 3] = dx_m
    return T


def reads(regime: str, seed: int, angles, yaws, lateral_m: float) -> dict:
    """{angle: [alpha change + dy per yaw]}, and the grey reads' verdicts and CPU ms."""
    import mujoco

    import sim.port_world as port_world
    from qpservo.perception.port_chain import PortChain
    from qpservo.run.port_runner import with_overrides
    from qpservo.task.eye_in_hand import EyeInHandTask

    base = EyeInHandTask.from_yaml(ROOT / "tasks/refuel_port.yaml")
    task = with_overrides(
        base,
        (
            ("scene.lighting", regime),
            ("perception.segmenter", "unet"),
            ("perception.features", "matched"),
        ),
    )
    out: dict = {a: [] for a in angles}
    out["resolved"], out["chain_ms"] = [], []
    with port_world.PortWorld(task, seed=seed, image_size=(320, 240)) as w:
        K = w.intrinsics
        chains = {
            a: PortChain.from_task(with_overrides(task, (("perception.angle", a),))) for a in angles
        }
        view = w.desired_view()
        taught = {a: c.teach(*view, K) for a, c in chains.items()}
        for dy in yaws:
            w.data.qpos[w._qadr] = w.ik_camera(w.T_wc_star @ _turn(dy, lateral_m))
            mujoco.mj_forward(w.model, w.data)
            rgbd = w.capture_rgbd()
            for a, c in chains.items():
                c._last = None
                t0 = time.process_time()
                f = c.observe(*rgbd, K)
                ms = 1e3 * (time.process_time() - t0)
                err = (
                    _alpha_deg(f.observation) - _alpha_deg(taught[a].observation) + dy
                    if f.observation is not None
                    else float("nan")
                )
                out[a].append(err)
                if a == "grey":
                    out["resolved"].append(bool(f.angle is not None and f.angle.ok))
                    out["chain_ms"].append(ms)
    return out


def main(argv=None) -> int:
    from qpservo.run.port_lighting_bench import parse_lighting

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lighting", default="all")
    ap.add_argument("--seeds", default="1,3")
    ap.add_argument("--yaws", default="0,0.4,-0.4,1,-1", help="camera yaws about the axis [deg]")
    ap.add_argument("--lateral-mm", type=float, default=0.2)
    ap.add_argument("--angles", default="match,grey")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    regimes = parse_lighting(args.lighting) or ["nominal"]
    seeds = [int(s) for s in args.seeds.split(",")]
    yaws = [float(y) for y in args.yaws.split(",")]
    angles = args.angles.split(",")
    rows = []
    print("| regime | seed | " + " | ".join(f"{a}: max abs error [deg]" for a in angles)
          + " | grey resolved |")  # fmt: skip
    print("|---|---|" + "---|" * len(angles) + "---|")
    for g in regimes:
        for s in seeds:
            r = reads(g, s, angles, yaws, 1e-3 * args.lateral_mm)
            rows.append({"regime": g, "seed": s, "yaws_deg": yaws, **r})
            cells = " | ".join(f"{np.nanmax(np.abs(r[a])):.2f}" for a in angles)
            res = f"{sum(r['resolved'])}/{len(yaws)}" if "grey" in angles else "–"
            print(f"| {g} | {s} | {cells} | {res} |", flush=True)
    for a in angles:
        e = np.abs(np.concatenate([np.asarray(r[a], float) for r in rows]))
        med, p95, top = np.nanmedian(e), np.nanpercentile(e, 95), np.nanmax(e)
        print(f"{a}: abs error median {med:.3f} deg, p95 {p95:.3f}, max {top:.3f} "
              f"over {e.size} frames")  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
