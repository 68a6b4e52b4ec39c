"""Rendered segmentation datasets: images under randomised lighting regimes, labels from
MuJoCo's segmentation render (``qpservo data render``; the layout is described in
``qpservo.learn.data``).

Per sample (seeded by its own seed; the regime is ``REGIMES[seed % len(REGIMES)]``):
the world's seeded trial draw (fixture place, camera jitter, arm pose) with the peg, for
half the samples, moved by IK to a point above the hole (the alignment / insertion
views); a random camera of the stereo rig; scene randomisation (each light's intensity,
direction and colour, the ambient light, the colours of the peg, the fixture's red walls
and the arm, the lights' specular strength) and image-space effects (exposure gain,
defocus, motion blur, sensor noise, JPEG). Regimes push one of these to an extreme.
The held-out split uses seeds from ``TEST_SEED_BASE`` on (never used in training).

Not yet here: the eye-in-hand port family, distractors and occluders.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import cv2
import numpy as np

STEREO_CLASSES = ("background", "peg", "hole")
REGIMES = (
    "nominal",
    "bright",
    "dark",
    "coloured",
    "glare",
    "flicker",
    "defocus",
    "motion_blur",
    "noise_jpeg",
)
TEST_SEED_BASE = 1_000_000
SPLIT_SEED_BASE = {"train": 0, "test": TEST_SEED_BASE}


def draw_params(regime: str, rng: np.random.Generator, n_lights: int) -> dict:
    """The randomisation of one sample: plain floats and lists (recorded in the index)."""
    if regime not in REGIMES:
        raise ValueError(f"unknown lighting regime {regime!r}; one of {REGIMES}")
    p = {
        "light_scale": rng.uniform(0.7, 1.3, n_lights).tolist(),
        "light_tilt_deg": rng.uniform(0.0, 15.0, n_lights).tolist(),
        "light_colour": (1.0 + rng.uniform(-0.08, 0.08, 3)).tolist(),
        "ambient_scale": float(rng.uniform(0.7, 1.3)),
        "specular": float(rng.uniform(0.0, 0.3)),
        "rgba_jitter": rng.uniform(-0.06, 0.06, (3, 3)).tolist(),  # peg, walls, arm
        "exposure": float(rng.uniform(0.85, 1.15)),
        "defocus_sigma_px": float(rng.uniform(0.0, 0.6)),
        "motion_px": 0.0,
        "motion_angle_deg": float(rng.uniform(0, 180)),
        "noise_sigma": float(rng.uniform(0.0, 3.0)),
        "jpeg_quality": int(rng.integers(80, 101)),
        "near_hole": bool(rng.random() < 0.5),
    }
    if regime == "bright":
        p["light_scale"] = rng.uniform(1.6, 2.6, n_lights).tolist()
        p["exposure"] = float(rng.uniform(1.1, 1.5))
    elif regime == "dark":
        p["light_scale"] = rng.uniform(0.15, 0.5, n_lights).tolist()
        p["ambient_scale"] = float(rng.uniform(0.2, 0.6))
        p["exposure"] = float(rng.uniform(0.6, 0.9))
    elif regime == "coloured":
        p["light_colour"] = rng.uniform(0.55, 1.0, 3).tolist()
    elif regime == "glare":
        p["light_scale"][0] = float(rng.uniform(2.0, 3.0))
        p["light_tilt_deg"][0] = float(rng.uniform(20.0, 45.0))
        p["specular"] = float(rng.uniform(0.6, 1.0))
    elif regime == "flicker":
        p["light_scale"] = rng.uniform(0.3, 2.0, n_lights).tolist()
        p["exposure"] = float(rng.uniform(0.7, 1.4))
    elif regime == "defocus":
        p["defocus_sigma_px"] = float(rng.uniform(1.0, 2.5))
    elif regime == "motion_blur":
        p["motion_px"] = float(rng.uniform(3.0, 9.0))
    elif regime == "noise_jpeg":
        p["noise_sigma"] = float(rng.uniform(6.0, 14.0))
        p["jpeg_quality"] = int(rng.integers(30, 60))
    return p


class StereoRenderer:
    """Draws and renders samples of the peg-in-hole family from one task's world."""

    def __init__(self, task, *, size: tuple[int, int]) -> None:
        from sim.world import World

        self.world = World(task, seed=0, trial=None, image_size=size, randomize=True)
        m, ids = self.world.model, self.world.ids
        self._ambient = m.vis.headlight.ambient.copy()
        self._rgba = m.geom_rgba.copy()
        self._groups = [
            sorted(ids.peg_geoms),
            sorted(ids.red_geoms),
            [i for i in range(m.ngeom) if i not in ids.fixture_geoms and i not in ids.peg_geoms],
        ]

    def _place(self, p: dict, rng: np.random.Generator) -> None:
        w = self.world
        if not p["near_hole"]:
            return
        top = w._fixture["top"]
        target = np.array([*w.hole_xy, top]) + np.array(
            [*rng.uniform(-0.03, 0.03, 2), rng.uniform(0.005, 0.12)]
        )
        _, R = w.fk_tcp(w.q0)
        try:
            q = w.ik(target, R, w.q0)
        except (ValueError, RuntimeError):
            return  # keep the drawn start pose
        w.arm.start(q)

    def _scene(self, p: dict) -> None:
        m = self.world.model
        for k in range(m.nlight):
            d = m.light_dir[k].copy()
            tilt = math.radians(p["light_tilt_deg"][k])
            axis = np.cross(d, [0.0, 0.0, 1.0])
            axis /= max(np.linalg.norm(axis), 1e-9)
            d = d * math.cos(tilt) + np.cross(axis, d) * math.sin(tilt)  # Rodrigues, axis ⟂ d
            m.light_dir[k] = d / np.linalg.norm(d)
            m.light_diffuse[k] = (
                m.light_diffuse[k] * p["light_scale"][k] * np.array(p["light_colour"])
            )
            m.light_specular[k] = [p["specular"]] * 3
        m.vis.headlight.ambient = self._ambient * p["ambient_scale"] * np.array(p["light_colour"])
        m.geom_rgba[:] = self._rgba
        for group, jit in zip(self._groups, p["rgba_jitter"], strict=True):
            m.geom_rgba[group, :3] = np.clip(self._rgba[group, :3] + jit, 0.0, 1.0)

    def render(self, seed: int, regime: str) -> tuple[np.ndarray, np.ndarray, dict]:
        """One sample: (H, W, 3) uint8 RGB, (H, W) uint8 label, its record."""
        rng = np.random.default_rng(seed)
        w = self.world
        w.reset(seed=seed, trial=None)  # restores the lights' intensity and direction
        p = draw_params(regime, rng, w.model.nlight)
        self._place(p, rng)
        self._scene(p)
        view = "left" if rng.random() < 0.5 else "right"
        img = w.render(view)
        seg = w.segmentation(view)
        label = np.zeros(img.shape[:2], np.uint8)
        label[seg["hole"]] = 1 + STEREO_CLASSES[1:].index("hole")
        label[seg["peg"]] = 1 + STEREO_CLASSES[1:].index("peg")
        img = image_effects(img, p, rng)
        return img, label, {"seed": seed, "regime": regime, "view": view, "params": p}


def image_effects(img: np.ndarray, p: dict, rng: np.random.Generator) -> np.ndarray:
    """Exposure, defocus (Gaussian), motion blur (a line kernel), noise, JPEG round trip."""
    out = img.astype(np.float32) * p["exposure"]
    if p["defocus_sigma_px"] > 0.05:
        out = cv2.GaussianBlur(out, (0, 0), p["defocus_sigma_px"])
    if p["motion_px"] >= 1.0:
        n = int(math.ceil(p["motion_px"])) | 1
        k = np.zeros((n, n), np.float32)
        k[n // 2, :] = 1.0
        rot = cv2.getRotationMatrix2D((n / 2 - 0.5, n / 2 - 0.5), p["motion_angle_deg"], 1.0)
        k = cv2.warpAffine(k, rot, (n, n))
        out = cv2.filter2D(out, -1, k / max(k.sum(), 1e-6))
    out = out + rng.normal(0.0, p["noise_sigma"], out.shape).astype(np.float32)
    out = np.clip(out, 0, 255).astype(np.uint8)
    if p["jpeg_quality"] < 100:
        ok, buf = cv2.imencode(
            ".jpg", out[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, p["jpeg_quality"]]
        )
        out = cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1]
    return np.ascontiguousarray(out)


def render_split(
    tasks: list,
    out: str | Path,
    split: str,
    n: int,
    *,
    size: tuple[int, int] = (320, 240),
    log=None,
) -> int:
    """Render ``n`` samples per task into ``out/split`` (resumable: samples already in the
    index are kept). Returns how many were rendered now."""
    if split not in SPLIT_SEED_BASE:
        raise ValueError(f"split must be one of {tuple(SPLIT_SEED_BASE)}, got {split!r}")
    d = Path(out) / split
    d.mkdir(parents=True, exist_ok=True)
    (Path(out) / "classes.json").write_text(json.dumps(list(STEREO_CLASSES)) + "\n")
    index = d / "index.jsonl"
    done = set()
    if index.is_file():
        done = {json.loads(line)["id"] for line in index.read_text().splitlines() if line}
    made, t0, total = 0, time.perf_counter(), n * len(tasks)
    with index.open("a") as fh:
        for ti, task in enumerate(tasks):
            renderer = None
            for i in range(n):
                sid = f"{task.name}_{i:06d}"
                if sid in done:
                    continue
                renderer = renderer or StereoRenderer(task, size=size)
                seed = SPLIT_SEED_BASE[split] + ti * 100_000 + i
                img, lab, rec = renderer.render(seed, REGIMES[seed % len(REGIMES)])
                cv2.imwrite(str(d / f"{sid}.png"), img[..., ::-1])
                cv2.imwrite(str(d / f"{sid}_label.png"), lab)
                fh.write(json.dumps({"id": sid, "task": task.name, **rec}) + "\n")
                fh.flush()
                made += 1
                if log is not None:
                    k = ti * n + i + 1
                    rate = made / (time.perf_counter() - t0)
                    log(f"\r{split}: {k}/{total} ({rate:.1f}/s, eta {(total - k) / rate:.0f} s)")
            if renderer is not None:
                renderer.world.close()
    if log is not None:
        log("\n")
    return made
