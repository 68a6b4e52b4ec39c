"""MuJoCo renders of the refuelling port with ground truth, per lighting regime, for
``match_bench.py --renders``.

For each regime (``--lighting``, issue 17's presets of ``sim/lighting.py``) and each seed the
port world draws a port pose and the regime's parameters (lights, materials, camera effects,
the flicker's phase, the occluder's pass); the camera is put at a pose drawn around the
desired one (``--depth-mm`` along the axis, ``--lateral-mm`` across, any rotation about the
axis, ``--tilt-deg``), or at the episode's start pose with ``--starts``. The frame is taken
at a time drawn per seed (for ``occluder``: while the hose is over the port, anywhere from
grazing it to covering its centre), with the regime's image effects applied as the world's
``capture_rgbd`` does.

The truth is independent of any segmenter or matcher: the port's known geometry (the task's
``PortSpec.region_contours``: outer circle, inner circle, hinge block, in the port frame)
projected through the true camera pose and intrinsics gives the image polygons of the top
face (``region``, for exact moments), the centre's image (``x``, ``y``) and the image angle
of the port's x axis against the taught view's (``angle_deg``). MuJoCo's segmentation of the
top face is written too (``true_mask``, occluded parts excluded).

Masks written per frame, as the port chain (``qpservo.perception.port_chain``) would get
them: ``threshold`` (the classical segmenter's soft ``port_top``; where it finds no ring,
every threshold pixel, as the chain's matched features do) and, with ``--unet``, the
shipped port U-Net's ``port_top``; the same for the template (the taught view, nominal light).

    .venv/bin/python benchmarks/port_renders.py --out runs/port_renders --lighting all [--n 20]
    .venv/bin/python benchmarks/match_bench.py --renders-only --renders runs/port_renders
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
from qpservo.settings.lighting import LIGHTING_PRESETS  # noqa: E402
from qpservo.task.eye_in_hand import EyeInHandTask  # noqa: E402
from qpservo.task.port import start_pose  # noqa: E402
from sim.port_world import open_port_world  # noqa: E402
from sim.scene_lighting import OCCLUDER_START_M  # noqa: E402

OCCLUDED_SPAN_M = 0.035  # occluder frames: the hose's centre within this of the port's [m]


def project(world, q: np.ndarray, pts_port: np.ndarray) -> np.ndarray:
    """(N, 2) image (u, v) [px] of points (N, 3) in the port frame seen from ``q``."""
    T_cp = np.linalg.inv(world.camera_pose(q)) @ world.T_wp
    p = pts_port @ T_cp[:3, :3].T + T_cp[:3, 3]
    x = p @ np.asarray(world.intrinsics).T
    return x[:, :2] / x[:, 2:3]


def port_centre_px(world, q: np.ndarray) -> np.ndarray:
    """The true image (u, v) [px] of the port's top-face centre from configuration ``q``."""
    return project(world, q, np.zeros((1, 3)))[0]


def port_angle_deg(world, q: np.ndarray) -> float:
    """The image angle [deg] of the port's x axis seen from configuration ``q`` (x right,
    y down, as the matcher's rotation acts on pixel coordinates)."""
    R_wc = world.camera_pose(q)[:3, :3]
    x_c = R_wc.T @ world.T_wp[:3, 0]
    return float(np.degrees(np.arctan2(x_c[1], x_c[0])))


def true_region(world, q: np.ndarray, task) -> dict:
    """The top face's image polygons [px] from the port's geometry: {"outer": [...],
    "holes": [...]}, each a list of (u, v) (the outer circle and the hinge block are outer
    boundaries, the inner circle a hole)."""
    cs = task.port.region_contours(512)
    polys = [project(world, q, np.c_[c, np.zeros(len(c))]).tolist() for c in cs]
    return {"outer": [polys[0], *polys[2:]], "holes": [polys[1]]}


def _pose(seed: int, args: argparse.Namespace) -> np.ndarray:
    """A camera pose (4, 4) in the port frame around the desired one (seeded)."""
    return start_pose(
        10_000 + seed,
        lateral_m=args.lateral_mm / 1e3,
        depth_m=args.depth_mm / 1e3,
        yaw_deg=180.0,
        tilt_deg=args.tilt_deg,
    )


def frame_time_s(world, seed: int) -> float:
    """The frame's time [s]: for ``occluder`` while the hose is over the port (its centre
    within ``OCCLUDED_SPAN_M`` of the port's along its line), else drawn in 0-5 s."""
    rng = np.random.default_rng((seed, 31))
    p = world.lighting.params
    if world.lighting.name != "occluder":
        return float(rng.uniform(0.0, 5.0))
    s = rng.uniform(-OCCLUDED_SPAN_M, OCCLUDED_SPAN_M)
    return float(p["occluder_t0_s"] + (s + OCCLUDER_START_M) / p["occluder_speed_m_s"])


def capture_at(world, q: np.ndarray, t_s: float) -> np.ndarray:
    """The (H, W, 3) RGB frame at ``q`` at time ``t_s`` under the world's preset (flicker,
    occluder, camera effects), as ``PortWorld.capture_rgbd`` takes it."""
    L = world.lighting
    L.before_render(world.model, world.data, t_s, world.T_wp[:3, 3])
    try:
        rgb, _ = world.render_at(q)
    finally:
        L.after_render(world.model, world.data)
    return L.frame(rgb, t_s)


def chain_masks(rgb: np.ndarray, seg: ClassicalPortSegmenter, unet) -> dict[str, np.ndarray]:
    """{"threshold": (H, W) uint8, "unet": ...}: the masks the port chain matches to (the
    soft coverage x 255 when the segmenter gives one; for the threshold without a ring,
    every threshold pixel; the U-Net's port_top x 255). A segmenter seeing nothing gives
    an all-zero mask."""
    out = {}
    try:
        m = seg.segment(rgb)
        soft = m.get("port_top_soft")
        out["threshold"] = np.round(255 * (soft if soft is not None else m["port_top"]))
    except SegmentationFailed:
        out["threshold"] = 255.0 * seg.steel(rgb)
    if unet is not None:
        try:
            out["unet"] = 255.0 * unet.segment(rgb)["port_top"]
        except SegmentationFailed:
            out["unet"] = np.zeros(rgb.shape[:2])
    return {k: v.astype(np.uint8) for k, v in out.items()}


def save_png(path: Path, image: np.ndarray) -> None:
    img = image.astype(np.uint8) * 255 if image.dtype == bool else image
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(str(path), img):
        raise SystemExit(f"cannot write {path}")


def _save_masks(out: Path, name: str, masks: dict[str, np.ndarray]) -> dict[str, str]:
    names = {}
    for k, m in masks.items():
        save_png(out / f"{name}_{k}.png", m)
        names[k] = f"{name}_{k}.png"
    return names


def template_entry(world, task, out: Path, seg, unet) -> dict:
    """The taught view (desired pose, nominal light): image, exact and chain masks, the
    port centre's image as the reference point, and the top face's polygons projected from
    the port's geometry (``region``: ``match_bench.py --teach polygon``'s template)."""
    rgb, _ = world.desired_view()
    save_png(out / "template.png", rgb)
    save_png(out / "template_exact.png", world.region_mask(world.desired_q))
    ref = port_centre_px(world, world.desired_q)
    return {
        "image": "template.png",
        "mask": "template_exact.png",
        "masks": _save_masks(out, "template", chain_masks(rgb, seg, unet)),
        "ref": ref.tolist(),
        "region": true_region(world, world.desired_q, task),
    }


def add_template_region(folder: Path, task) -> None:
    """``--template-region-only``: write the taught view's polygons (``template.region``)
    into an existing folder's truth.json (rendered before they were written), after
    checking that the folder's taught view is this task's: its exact mask must equal the
    one rendered now. The old file is kept as truth_before_region.json."""
    path = folder / "truth.json"
    spec = json.loads(path.read_text())
    with open_port_world(task, seed=0) as world:
        now = world.region_mask(world.desired_q)
        old = cv2.imread(str(folder / spec["template"]["mask"]), cv2.IMREAD_GRAYSCALE)
        if old is None or old.shape != now.shape or np.any((old > 127) != now.astype(bool)):
            raise SystemExit(
                f"{folder}: its taught view's exact mask differs from task {task.name!r}'s; "
                "pass the --task it was rendered with, or re-render the folder"
            )
        ref = port_centre_px(world, world.desired_q)
        if not np.allclose(ref, spec["template"]["ref"], atol=1e-6):
            raise SystemExit(f"{folder}: its taught view's centre differs from this task's")
        region = true_region(world, world.desired_q, task)
    if not (folder / "truth_before_region.json").exists():
        (folder / "truth_before_region.json").write_text(path.read_text())
    spec["template"]["region"] = region
    path.write_text(json.dumps(spec))
    print(f"wrote template.region into {path}")


def regime_frames(task, regime: str, args, seg, unet, a0: float) -> list[dict]:
    """Render ``args.n`` frames of one regime (seeds ``args.seed0 + k``)."""
    spec = task.model_dump()
    spec["scene"]["lighting"] = {"preset": regime}
    task = EyeInHandTask.from_dict(spec)
    frames = []
    with open_port_world(task, seed=0) as world:
        for k in range(args.n):
            seed = args.seed0 + k
            world.reset(seed)
            q = world.q0 if args.starts else world.ik_camera(world.T_wp @ _pose(seed, args))
            rgb = capture_at(world, q, frame_time_s(world, seed))
            name = f"{regime}_{seed:04d}"
            save_png(args.out / f"{name}.png", rgb)
            save_png(args.out / f"{name}_exact.png", world.region_mask(q))
            u, v = port_centre_px(world, q)
            da = (port_angle_deg(world, q) - a0 + 180.0) % 360.0 - 180.0
            frames.append(
                {
                    "image": f"{name}.png",
                    "regime": regime,
                    "seed": seed,
                    "x": float(u),
                    "y": float(v),
                    "angle_deg": da,
                    "true_mask": f"{name}_exact.png",
                    "region": true_region(world, q, task),
                    "masks": _save_masks(args.out, name, chain_masks(rgb, seg, unet)),
                }
            )
            print(f"\r{regime}: {k + 1}/{args.n} frames", end="", file=sys.stderr)
    print(file=sys.stderr)
    return frames


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--n", type=int, default=20, help="frames per regime (one seed each)")
    ap.add_argument("--seed0", type=int, default=0, help="first seed")
    ap.add_argument("--lighting", default="nominal", help="'all' or comma-separated presets")
    ap.add_argument("--unet", action="store_true", help="also the shipped port U-Net's masks")
    ap.add_argument("--task", default=str(ROOT / "tasks" / "refuel_port.yaml"))
    ap.add_argument("--depth-mm", type=float, default=30.0, help="+- along the axis [mm]")
    ap.add_argument("--lateral-mm", type=float, default=30.0, help="+- across the axis [mm]")
    ap.add_argument("--tilt-deg", type=float, default=5.0, help="+- of the optical axis [deg]")
    ap.add_argument("--starts", action="store_true", help="the episodes' start poses instead")
    ap.add_argument(
        "--template-region-only", action="store_true",
        help="only add the taught view's polygons to --out's existing truth.json",
    )  # fmt: skip
    args = ap.parse_args(argv)
    if args.template_region_only:
        add_template_region(args.out, EyeInHandTask.from_yaml(args.task))
        return 0
    regimes = LIGHTING_PRESETS if args.lighting == "all" else tuple(args.lighting.split(","))
    bad = [r for r in regimes if r not in LIGHTING_PRESETS]
    if bad:
        raise SystemExit(f"--lighting: unknown presets {bad}; one of {LIGHTING_PRESETS}")
    task = EyeInHandTask.from_yaml(args.task)
    args.out.mkdir(parents=True, exist_ok=True)
    seg = ClassicalPortSegmenter.from_settings(task.segmentation)
    unet = None
    if args.unet:
        from qpservo.perception.unet import UNetSegmenter

        unet = UNetSegmenter.for_task(task, threads=1)
    with open_port_world(task, seed=0) as world:
        tpl = template_entry(world, task, args.out, seg, unet)
        a0 = port_angle_deg(world, world.desired_q)
    frames = []
    for regime in regimes:
        frames += regime_frames(task, regime, args, seg, unet, a0)
    truth = {"template": tpl, "min_score": 0.7, "scale_range": [0.6, 1.7], "frames": frames}
    (args.out / "truth.json").write_text(json.dumps(truth))
    print(f"wrote {len(frames)} frames and {args.out}/truth.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
