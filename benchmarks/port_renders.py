"""MuJoCo renders of the refuelling port with ground truth, for ``match_bench.py --renders``.

For each seed the port world draws a port pose; the camera is put at a pose drawn around the
desired one within the matcher's configured range (``--depth-mm`` along the axis, i.e. the
scale range; ``--lateral-mm``; any rotation about the axis; ``--tilt-deg``), or at the episode's
start pose with ``--starts``. The wrist camera's frame there is written with the true image
position of the port's centre
(the projection of its 3-D centre through the true camera), the exact top-face mask (MuJoCo's
segmentation) and the classical segmenter's mask. The template is the desired view (camera
15 cm above the port) with its exact mask, its reference point the port centre's image.

Lighting: the world's nominal light only; the named lighting regimes are issue 17's (each
frame is tagged ``nominal`` so the bench's per-regime table has one row).

    .venv/bin/python benchmarks/port_renders.py --out runs/port_renders [--n 40] [--task ...]
    .venv/bin/python benchmarks/match_bench.py --quick --renders runs/port_renders
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MUJOCO_GL", "egl")

from qpservo.perception.port_segmentation import (  # noqa: E402
    ClassicalPortSegmenter,
    SegmentationFailed,
)
from qpservo.task.eye_in_hand import EyeInHandTask  # noqa: E402
from qpservo.task.port import start_pose  # noqa: E402
from sim.port_world import open_port_world  # noqa: E402


def port_centre_px(world, q: np.ndarray) -> np.ndarray:
    """The true image (u, v) [px] of the port's top-face centre from configuration ``q``."""
    T_wc = world.camera_pose(q)
    p_c = np.linalg.inv(T_wc) @ world.T_wp[:, 3]
    x = world.intrinsics @ p_c[:3]
    return x[:2] / x[2]


def _pose(seed: int, args: argparse.Namespace) -> np.ndarray:
    """A camera pose (4, 4) in the port frame around the desired one (seeded)."""
    return start_pose(
        10_000 + seed,
        lateral_m=args.lateral_mm / 1e3,
        depth_m=args.depth_mm / 1e3,
        yaw_deg=180.0,
        tilt_deg=args.tilt_deg,
    )


def port_angle_deg(world, q: np.ndarray) -> float:
    """The image angle [deg] of the port's x axis seen from configuration ``q`` (x right,
    y down, as the matcher's rotation acts on pixel coordinates)."""
    R_wc = world.camera_pose(q)[:3, :3]
    x_c = R_wc.T @ world.T_wp[:3, 0]
    return float(np.degrees(np.arctan2(x_c[1], x_c[0])))


def save_png(path: Path, image: np.ndarray) -> None:
    img = image.astype(np.uint8) * 255 if image.dtype == bool else image
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(str(path), img):
        raise SystemExit(f"cannot write {path}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--n", type=int, default=40, help="frames (one seed each)")
    ap.add_argument("--task", default=str(ROOT / "tasks" / "refuel_port.yaml"))
    ap.add_argument("--depth-mm", type=float, default=15.0, help="+- along the axis [mm]")
    ap.add_argument("--lateral-mm", type=float, default=30.0, help="+- across the axis [mm]")
    ap.add_argument("--tilt-deg", type=float, default=3.0, help="+- of the optical axis [deg]")
    ap.add_argument("--starts", action="store_true", help="the episodes' start poses instead")
    args = ap.parse_args(argv)
    task = EyeInHandTask.from_yaml(args.task)
    args.out.mkdir(parents=True, exist_ok=True)
    seg = ClassicalPortSegmenter()
    frames = []
    with open_port_world(task, seed=0) as world:
        rgb, _ = world.desired_view()
        save_png(args.out / "template.png", rgb)
        save_png(args.out / "template_mask.png", world.region_mask(world.desired_q))
        ref = port_centre_px(world, world.desired_q)
        a0 = port_angle_deg(world, world.desired_q)
        for seed in range(args.n):
            world.reset(seed)
            q = world.q0 if args.starts else world.ik_camera(world.T_wp @ _pose(seed, args))
            rgb, _ = world.render_at(q)
            name = f"f{seed:03d}"
            save_png(args.out / f"{name}.png", rgb)
            save_png(args.out / f"{name}_exact.png", world.region_mask(q))
            frame = {"image": f"{name}.png", "regime": "nominal", "true_mask": f"{name}_exact.png"}
            try:
                raw = next(iter(seg.segment(rgb).values()))
                save_png(args.out / f"{name}_segmentation.png", raw > 0)
                frame["raw_mask"] = f"{name}_segmentation.png"
            except SegmentationFailed:
                pass
            u, v = port_centre_px(world, q)
            da = (port_angle_deg(world, q) - a0 + 180.0) % 360.0 - 180.0
            frames.append({**frame, "x": float(u), "y": float(v), "angle_deg": da})
            print(f"\r{seed + 1}/{args.n} frames", end="", file=sys.stderr)
    print(file=sys.stderr)
    truth = {
        "template": {"image": "template.png", "mask": "template_mask.png", "ref": ref.tolist()},
        "min_score": 0.5,
        "frames": frames,
    }
    (args.out / "truth.json").write_text(json.dumps(truth, indent=1))
    print(f"wrote {len(frames)} frames and {args.out}/truth.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
