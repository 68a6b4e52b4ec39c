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

Port family (``PortRenderer``): the wrist camera between the seeded start pose and the
desired pose, label ``port_top`` (ring + hinge). Not yet here: distractors and occluders.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import mujoco
import numpy as np

STEREO_CLASSES = ("background", "peg", "hole")
PORT_CLASSES = ("background", "port_top")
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


@dataclass(frozen=True)
class SceneBase:
    """The model fields a sample changes, as compiled (restored before each draw)."""

    ambient: np.ndarray
    light_dir: np.ndarray
    light_diffuse: np.ndarray
    geom_rgba: np.ndarray
    mat_rgba: np.ndarray
    mat_specular: np.ndarray
    mat_shininess: np.ndarray

    @classmethod
    def of(cls, m: mujoco.MjModel) -> SceneBase:
        return cls(
            m.vis.headlight.ambient.copy(),
            m.light_dir.copy(),
            m.light_diffuse.copy(),
            m.geom_rgba.copy(),
            m.mat_rgba.copy(),
            m.mat_specular.copy(),
            m.mat_shininess.copy(),
        )


def draw_materials(seed: int, regime: str) -> dict:
    """Material draws (specular, shininess scale) from their own stream, so they do not
    shift the other draws of the sample."""
    rng = np.random.default_rng((seed, 1))
    lo, hi = (1.5, 2.5) if regime == "glare" else (0.6, 1.4)
    return {
        "mat_specular_scale": float(rng.uniform(lo, hi)),
        "mat_shininess_scale": float(rng.uniform(0.6, 1.4)),
    }


def randomise_scene(m: mujoco.MjModel, p: dict, groups: list, base: SceneBase) -> None:
    """Apply a sample's scene draws: each light's direction (tilted from its current one),
    intensity and colour, the ambient light, colour jitter per geom group (on the rgba of
    the geoms without a material, and on the materials'), the materials' specular and
    shininess."""
    for k in range(m.nlight):
        d = m.light_dir[k].copy()
        tilt = math.radians(p["light_tilt_deg"][k])
        axis = np.cross(d, [0.0, 0.0, 1.0])
        axis /= max(np.linalg.norm(axis), 1e-9)
        d = d * math.cos(tilt) + np.cross(axis, d) * math.sin(tilt)  # Rodrigues, axis ⟂ d
        m.light_dir[k] = d / np.linalg.norm(d)
        m.light_diffuse[k] = m.light_diffuse[k] * p["light_scale"][k] * np.array(p["light_colour"])
        m.light_specular[k] = [p["specular"]] * 3
    m.vis.headlight.ambient = base.ambient * p["ambient_scale"] * np.array(p["light_colour"])
    m.geom_rgba[:] = base.geom_rgba
    m.mat_rgba[:] = base.mat_rgba
    for group, jit in zip(groups, p["rgba_jitter"], strict=True):
        # a geom with a material keeps its (default) rgba: MuJoCo draws the material's
        # colour only while the geom's rgba is the default grey
        bare = [g for g in group if m.geom_matid[g] < 0]
        m.geom_rgba[bare, :3] = np.clip(base.geom_rgba[bare, :3] + jit, 0.0, 1.0)
        mats = sorted({int(m.geom_matid[g]) for g in group} - {-1})
        m.mat_rgba[mats, :3] = np.clip(base.mat_rgba[mats, :3] + jit, 0.0, 1.0)
    m.mat_specular[:] = np.clip(base.mat_specular * p.get("mat_specular_scale", 1.0), 0, 1)
    m.mat_shininess[:] = np.clip(base.mat_shininess * p.get("mat_shininess_scale", 1.0), 0, 1)


class StereoRenderer:
    """Draws and renders samples of the peg-in-hole family from one task's world."""

    classes = STEREO_CLASSES

    def __init__(self, task, *, size: tuple[int, int]) -> None:
        from sim.world import World

        self.world = World(task, seed=0, trial=None, image_size=size, randomize=True)
        m, ids = self.world.model, self.world.ids
        self._base = SceneBase.of(m)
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

    def render(self, seed: int, regime: str) -> tuple[np.ndarray, np.ndarray, dict]:
        """One sample: (H, W, 3) uint8 RGB, (H, W) uint8 label, its record."""
        rng = np.random.default_rng(seed)
        w = self.world
        w.reset(seed=seed, trial=None)  # the trial's lights (intensity, direction)
        p = draw_params(regime, rng, w.model.nlight) | draw_materials(seed, regime)
        self._place(p, rng)
        randomise_scene(w.model, p, self._groups, self._base)
        view = "left" if rng.random() < 0.5 else "right"
        img = w.render(view)
        seg = w.segmentation(view)
        label = np.zeros(img.shape[:2], np.uint8)
        label[seg["hole"]] = 1 + STEREO_CLASSES[1:].index("hole")
        label[seg["peg"]] = 1 + STEREO_CLASSES[1:].index("peg")
        img = image_effects(img, p, rng)
        return img, label, {"seed": seed, "regime": regime, "view": view, "params": p}


class PortRenderer:
    """Samples of the eye-in-hand refuelling-port family: the wrist camera at a joint-space
    blend of the seeded start pose and the desired pose (the approach's views), the port's
    top face (ring + hinge) labelled ``port_top``."""

    classes = PORT_CLASSES

    def __init__(self, task, *, size: tuple[int, int]) -> None:
        from sim.port_world import PortWorld

        self.world = PortWorld(task, seed=0, image_size=size)
        m = self.world.model
        self._base = SceneBase.of(m)
        top = set(self.world._top_geoms)
        self._groups = [sorted(top), [i for i in range(m.ngeom) if i not in top], []]

    def render(self, seed: int, regime: str) -> tuple[np.ndarray, np.ndarray, dict]:
        rng = np.random.default_rng(seed)
        w, m, b = self.world, self.world.model, self._base
        w.reset(seed=seed)
        m.light_dir[:], m.light_diffuse[:] = b.light_dir, b.light_diffuse
        p = draw_params(regime, rng, m.nlight) | draw_materials(seed, regime)
        p["pose_blend"] = float(rng.uniform(0.0, 1.0))
        randomise_scene(m, p, self._groups, b)
        q = w.q0 + p["pose_blend"] * (w.desired_q - w.q0)
        img, _ = w.render_at(q)
        label = w.region_mask(q).astype(np.uint8)
        img = image_effects(img, p, rng)
        return img, label, {"seed": seed, "regime": regime, "view": "wrist", "params": p}


def renderer_for(task, *, size: tuple[int, int]):
    """The family's renderer: PortRenderer for an eye-in-hand task, else StereoRenderer."""
    if getattr(task, "mode", None) == "eye_in_hand":
        return PortRenderer(task, size=size)
    return StereoRenderer(task, size=size)


def image_effects(img: np.ndarray, p: dict, rng: np.random.Generator) -> np.ndarray:
    """Exposure, defocus (Gaussian), motion blur (a line kernel), noise, JPEG round trip."""
    out = img.astype(np.float32) * p["exposure"]
    if p["defocus_sigma_px"] > 0.05:
        out = cv2.GaussianBlur(out, (0, 0), p["defocus_sigma_px"])
    if p["motion_px"] >= 1.0:
        n = int(math.ceil(p["motion_px"])) | 1
        line = np.zeros((n, n), np.float32)
        line[n // 2, :] = 1.0
        rot = cv2.getRotationMatrix2D((n / 2 - 0.5, n / 2 - 0.5), p["motion_angle_deg"], 1.0)
        k = np.asarray(cv2.warpAffine(line, rot, (n, n)), np.float32)
        out = cv2.filter2D(out, -1, k / max(k.sum(), 1e-6))
    out = out + rng.normal(0.0, p["noise_sigma"], out.shape).astype(np.float32)
    out = np.clip(out, 0, 255).astype(np.uint8)
    if p["jpeg_quality"] < 100:
        ok, buf = cv2.imencode(
            ".jpg", out[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, p["jpeg_quality"]]
        )
        decoded = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        if decoded is None:
            raise RuntimeError("JPEG round trip failed (cv2.imdecode returned nothing)")
        out = decoded[..., ::-1]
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
    families = {getattr(t, "mode", None) == "eye_in_hand" for t in tasks}
    if len(families) != 1:
        raise ValueError("render one task family per dataset (peg-in-hole or port), not both")
    classes = PORT_CLASSES if families.pop() else STEREO_CLASSES
    (Path(out) / "classes.json").write_text(json.dumps(list(classes)) + "\n")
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
                renderer = renderer or renderer_for(task, size=size)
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
