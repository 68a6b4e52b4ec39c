"""Lighting regimes: the named randomisations shared by the dataset generator
(``sim.dataset``) and the scene presets of the simulated worlds (``sim.scene_lighting``).

A regime pushes one thing to an extreme: the lights (bright, dark, coloured, glare,
flicker) or the camera (defocus, motion blur, noise + JPEG). ``draw_params`` draws a
dataset sample's parameters (mild randomisation of everything, then the regime's
extreme); ``preset_params`` draws a scene preset's (the nominal scene, then the same
extreme), so a preset's ``nominal`` leaves the scene as built. ``image_effects`` applies
the camera-side part to a rendered frame.

Parameters are plain floats and lists (recorded in the dataset's index and in reports):
``light_scale`` / ``light_tilt_deg`` per light, ``light_colour`` (3,), ``ambient_scale``,
``specular`` (the lights' specular term), ``exposure`` (gain), ``defocus_sigma_px``,
``motion_px`` / ``motion_angle_deg`` (a line kernel), ``noise_sigma`` [grey levels],
``jpeg_quality`` (100 = none).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np

from qpservo.settings.lighting import LIGHTING_PRESETS

# the dataset's regimes (its samples cycle through them by seed; keep the order)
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
PRESETS = LIGHTING_PRESETS  # the scene presets (``scene.lighting``)
_ALIASES = {"noise": "noise_jpeg"}  # a scene preset drawn as a dataset regime


def _extreme(regime: str, p: dict, rng: np.random.Generator, n_lights: int) -> None:
    """The regime's extreme, drawn on top of ``p`` (in place)."""
    regime = _ALIASES.get(regime, regime)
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


def draw_params(regime: str, rng: np.random.Generator, n_lights: int) -> dict:
    """The randomisation of one dataset sample: plain floats and lists (recorded in the
    index)."""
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
    _extreme(regime, p, rng, n_lights)
    return p


def preset_params(name: str, seed: int, n_lights: int) -> dict:
    """A scene preset's parameters: the nominal scene (every scale 1, no camera effect),
    then the regime's extreme drawn from ``seed``. ``flicker`` adds its time course
    (``flicker_amp``, ``flicker_hz``, ``flicker_phase``), ``occluder`` the hose's pass
    (``occluder_*``, see ``sim.scene_lighting``)."""
    if name not in PRESETS:
        raise ValueError(f"unknown lighting preset {name!r}; one of {PRESETS}")
    rng = np.random.default_rng((int(seed), 17))
    p: dict = {
        "light_scale": [1.0] * n_lights,
        "light_tilt_deg": [0.0] * n_lights,
        "light_colour": [1.0, 1.0, 1.0],
        "ambient_scale": 1.0,
        "specular": None,  # None: the scene's own
        "mat_specular_scale": 1.0,
        "exposure": 1.0,
        "defocus_sigma_px": 0.0,
        "motion_px": 0.0,
        "motion_angle_deg": float(rng.uniform(0, 180)),
        "noise_sigma": 0.0,
        "jpeg_quality": 100,
    }
    _extreme(name, p, rng, n_lights)
    if name == "glare":
        p["mat_specular_scale"] = float(rng.uniform(1.5, 2.5))
    if name == "flicker":  # the drawn scales are the swing's extremes' scale
        p["light_scale"] = [1.0] * n_lights
        p["exposure"] = 1.0
        p["flicker_amp"] = float(rng.uniform(0.45, 0.7))
        p["flicker_hz"] = float(rng.uniform(0.8, 2.0))
        p["flicker_phase"] = float(rng.uniform(0, 2 * math.pi))
    if name == "occluder":
        p["occluder_t0_s"] = float(rng.uniform(0.2, 0.8))  # enters the view
        p["occluder_speed_m_s"] = float(rng.uniform(0.06, 0.09))
        p["occluder_heading_rad"] = float(rng.uniform(0, 2 * math.pi))
        p["occluder_offset_m"] = float(rng.uniform(-0.01, 0.01))  # off the centre line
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


def tilt_lights(m: mujoco.MjModel, p: dict) -> None:
    """Tilt each light's direction by ``light_tilt_deg`` (Rodrigues about the axis normal
    to it and to z), scale its diffuse term by ``light_scale`` and ``light_colour``."""
    for k in range(m.nlight):
        d = m.light_dir[k].copy()
        tilt = math.radians(p["light_tilt_deg"][k])
        axis = np.cross(d, [0.0, 0.0, 1.0])
        axis /= max(np.linalg.norm(axis), 1e-9)
        d = d * math.cos(tilt) + np.cross(axis, d) * math.sin(tilt)  # Rodrigues, axis ⟂ d
        m.light_dir[k] = d / np.linalg.norm(d)
        m.light_diffuse[k] = m.light_diffuse[k] * p["light_scale"][k] * np.array(p["light_colour"])
        if p["specular"] is not None:
            m.light_specular[k] = [p["specular"]] * 3


def randomise_scene(m: mujoco.MjModel, p: dict, groups: list, base: SceneBase) -> None:
    """Apply a sample's scene draws: each light's direction (tilted from its current one),
    intensity and colour, the ambient light, colour jitter per geom group (on the rgba of
    the geoms without a material, and on the materials'), the materials' specular and
    shininess."""
    tilt_lights(m, p)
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


def motion_kernel(length_px: float, angle_deg: float) -> np.ndarray:
    """(n, n) float32 line kernel of ``length_px`` at ``angle_deg``, summing to 1."""
    n = int(math.ceil(length_px)) | 1
    line = np.zeros((n, n), np.float32)
    line[n // 2, :] = 1.0
    rot = cv2.getRotationMatrix2D((n / 2 - 0.5, n / 2 - 0.5), angle_deg, 1.0)
    k = np.asarray(cv2.warpAffine(line, rot, (n, n)), np.float32)
    return k / max(float(k.sum()), 1e-6)


def image_effects(img: np.ndarray, p: dict, rng: np.random.Generator) -> np.ndarray:
    """Exposure, defocus (Gaussian), motion blur (a line kernel), noise, JPEG round trip,
    on an (H, W, 3) uint8 RGB image."""
    out = img.astype(np.float32) * p["exposure"]
    if p["defocus_sigma_px"] > 0.05:
        out = cv2.GaussianBlur(out, (0, 0), p["defocus_sigma_px"])
    if p["motion_px"] >= 1.0:
        out = cv2.filter2D(out, -1, motion_kernel(p["motion_px"], p["motion_angle_deg"]))
    if p["noise_sigma"] > 0:  # rng untouched without noise (the dataset draws sigma > 0)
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
