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
import time
from pathlib import Path

import cv2
import numpy as np

from sim.lighting import (  # the regimes live in sim.lighting (shared with the scene presets)
    REGIMES,
    SceneBase,
    draw_materials,
    draw_params,
    image_effects,
    randomise_scene,
)

STEREO_CLASSES = ("background", "peg", "hole")
PORT_CLASSES = ("background", "port_top")
TEST_SEED_BASE = 1_000_000
SPLIT_SEED_BASE = {"train": 0, "test": TEST_SEED_BASE}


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
