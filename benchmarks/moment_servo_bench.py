"""Eye-in-hand moment servo on the kinematic simulation: 100 seeds per port variant.

qpservo/testing/eye_in_hand_kinsim.py: a free-flying camera (640x480, fx = 385 px) over
the refuelling port, start drawn from +-30 mm lateral, +-50 mm depth, +-20 deg yaw,
+-10 deg tilt around the desired pose 15 cm above the port; exact images and planes.
Reports per variant: converged (<= 0.5 mm lateral, <= 1 mm depth, <= 0.5 deg yaw when
keyed, within 10 s), convergence time, the largest per-feature overshoot, the centroid
path's largest distance from the straight line.

    .venv/bin/python benchmarks/moment_servo_bench.py [--seeds 100] [--json out.json]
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

from qpservo.settings.eye_in_hand import EyeInHandSettings  # noqa: E402
from qpservo.testing import eye_in_hand_kinsim as ks  # noqa: E402

VARIANTS = {
    "keyed port, 6-DOF (moments + depth-plane tilt)": dict(keyed=True),
    "keyless port, 6-DOF (w_z held)": dict(keyed=False),
    "keyed port, L at the desired region": dict(
        keyed=True, settings=EyeInHandSettings(interaction_at="desired")
    ),
}


def run_variant(seeds: int, **kw) -> dict:
    rs = [ks.run(s, **kw) for s in range(seeds)]
    conv = [r for r in rs if r.converged]
    ts = [r.convergence_time_s for r in conv if r.convergence_time_s is not None]
    over = np.array([max(r.overshoot.values()) for r in rs])
    dev = np.array([r.path_deviation_px for r in rs])
    fin = {k: np.array([r.final[k] for r in rs]) for k in rs[0].final}
    return {
        "episodes": len(rs),
        "converged": len(conv),
        "alpha_controlled": sum(r.alpha_controlled for r in rs),
        "convergence_time_s": {
            "median": float(np.median(ts)) if ts else None,
            "max": float(np.max(ts)) if ts else None,
        },
        "overshoot_max": float(over.max()),
        "overshoot_over_5pct": int(np.sum(over > 0.05)),
        "path_deviation_px": {"median": float(np.median(dev)), "max": float(dev.max())},
        "path_over_2px": int(np.sum(dev > 2.0)),
        "final_worst": {k: float(v.max()) for k, v in fin.items()},
        "not_converged_seeds": [r.seed for r in rs if not r.converged],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    out = {}
    t0 = time.perf_counter()
    hdr = (
        f"{'variant':48s} {'conv':>8s} {'t_conv med/max [s]':>19s} {'overshoot max':>13s} "
        f"{'path dev med/max [px]':>22s} {'worst lat/depth/yaw/tilt':>28s}"
    )
    print(hdr)
    for name, kw in VARIANTS.items():
        r = run_variant(args.seeds, **kw)
        out[name] = r
        ct, pd, fw = r["convergence_time_s"], r["path_deviation_px"], r["final_worst"]
        print(
            f"{name:48s} {r['converged']:>3d}/{r['episodes']:<4d} "
            f"{ct['median']:>9.2f}/{ct['max']:<9.2f} {100 * r['overshoot_max']:>12.2f}% "
            f"{pd['median']:>11.3f}/{pd['max']:<10.3f} "
            f"{fw['lateral_mm']:.3f}mm/{fw['depth_mm']:.3f}mm/{fw['yaw_deg']:.2f}/"
            f"{fw['tilt_deg']:.3f}deg"
        )
    print(f"(yaw of the keyless port is not servoed; {time.perf_counter() - t0:.0f} s wall)")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
