"""A scene's lighting preset (``scene.lighting``) applied to a simulated world.

Both worlds (``sim.port_world``, ``sim.world``) hold one :class:`SceneLighting` per
episode and call it at four points:

- building: :func:`add_occluder` adds the occluder's body to the spec (only for the
  ``occluder`` preset, so every other preset compiles the scene unchanged);
- reset: :meth:`SceneLighting.apply` sets the lights (intensity, direction, colour),
  the ambient term and the materials' specular strength from the scene's own values;
- each frame: :meth:`~SceneLighting.before_render` (flicker: the lights' intensity at
  time t; occluder: the box's pose at time t), :meth:`~SceneLighting.after_render`
  (the box parked again, out of every view), :meth:`~SceneLighting.frame` (the
  camera's part on the rendered image: exposure, defocus, motion blur, noise + JPEG,
  its noise seeded by the preset's seed, the frame's time and the view);
- teaching: :meth:`~SceneLighting.nominal` (a context) renders the scene as built.

The occluder is a dark hose (a thin box lying across its motion, ``OCCLUDER_SIZE_M``)
moving on a straight line ``height_m`` above an anchor point of the world (the port's
centre, the hole's rim), shifted ``occluder_offset_m`` along its length: out of view at
first, it passes over part of the target and moves on. It has no collisions; depth
cameras see it.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator

import mujoco
import numpy as np

from sim.lighting import PRESETS, SceneBase, image_effects, preset_params, tilt_lights

OCCLUDER_BODY = "lighting_occluder"
OCCLUDER_SIZE_M = (0.005, 0.04, 0.004)  # half sizes: along the motion, across, up [m]
OCCLUDER_START_M = 0.10  # the box starts this far from the anchor along its line [m]
PARKED = np.array([0.0, 0.0, -5.0])  # below the floor, out of every view [m]
_IMAGE_KEYS = ("defocus_sigma_px", "motion_px", "noise_sigma")


def add_occluder(spec: mujoco.MjSpec, preset: str) -> None:
    """Add the occluder's mocap body to ``spec`` if ``preset`` is ``occluder``."""
    if preset not in PRESETS:
        raise ValueError(f"unknown lighting preset {preset!r}; one of {PRESETS}")
    if preset != "occluder":
        return
    body = spec.worldbody.add_body()
    body.name = OCCLUDER_BODY
    body.mocap = True
    body.pos = PARKED
    g = body.add_geom()
    g.name = OCCLUDER_BODY
    g.type = mujoco.mjtGeom.mjGEOM_BOX
    g.size = OCCLUDER_SIZE_M
    g.rgba = (0.09, 0.09, 0.10, 1.0)  # a dark glove / hose
    g.contype, g.conaffinity = 0, 0
    g.group = 1


class SceneLighting:
    """One episode's preset: ``name`` (one of ``PRESETS``) drawn from ``seed``."""

    def __init__(self, name: str, seed: int, *, n_lights: int, height_m: float = 0.05):
        self.name, self.seed = name, int(seed)
        self.params = preset_params(name, self.seed, n_lights)
        self.height_m = float(height_m)
        self._applied: tuple[np.ndarray, np.ndarray] | None = None  # diffuse, ambient
        self._base: SceneBase | None = None
        self._lights: tuple[np.ndarray, np.ndarray] | None = None

    @classmethod
    def for_episode(cls, settings, seed: int, *, n_lights: int, height_m: float = 0.05):
        """From ``scene.lighting`` (a ``LightingSettings``); its seed, else ``seed``."""
        s = seed if settings.seed is None else settings.seed
        return cls(settings.preset, s, n_lights=n_lights, height_m=height_m)

    @property
    def has_image_effects(self) -> bool:
        p = self.params
        return p["exposure"] != 1.0 or p["jpeg_quality"] < 100 or any(p[k] > 0 for k in _IMAGE_KEYS)

    def record(self) -> dict:
        """The preset as report data: name, seed and every drawn parameter."""
        return {"preset": self.name, "seed": self.seed, "params": dict(self.params)}

    # ------------------------------------------------------------------ reset
    def apply(self, m: mujoco.MjModel, base: SceneBase, *, light_dir=None, light_diffuse=None):
        """Set the lights, ambient and materials from the scene's own values: ``base``
        (as compiled) or, for the lights, ``light_dir`` / ``light_diffuse`` (nlight, 3)
        (the trial's, when the world draws its lights per episode)."""
        ld = base.light_dir if light_dir is None else np.asarray(light_dir, float)
        ldf = base.light_diffuse if light_diffuse is None else np.asarray(light_diffuse, float)
        self._base, self._lights = base, (ld.copy(), ldf.copy())
        m.light_dir[:], m.light_diffuse[:] = ld, ldf
        if self.name == "nominal":
            return
        p = self.params
        tilt_lights(m, p)
        m.vis.headlight.ambient = base.ambient * p["ambient_scale"] * np.array(p["light_colour"])
        m.mat_specular[:] = np.clip(base.mat_specular * p["mat_specular_scale"], 0.0, 1.0)
        self._applied = (m.light_diffuse.copy(), np.array(m.vis.headlight.ambient))

    @contextlib.contextmanager
    def nominal(self, m: mujoco.MjModel) -> Iterator[None]:
        """Within: the scene's lights and materials as built (teaching under the
        workshop's light); the preset's after."""
        if self._base is None or self.name == "nominal":
            yield
            return
        b, (ld, ldf) = self._base, self._lights or (None, None)
        now = (m.light_dir.copy(), m.light_diffuse.copy(), np.array(m.vis.headlight.ambient))
        spec = m.mat_specular.copy()
        m.light_dir[:], m.light_diffuse[:] = ld, ldf
        m.vis.headlight.ambient, m.mat_specular[:] = b.ambient, b.mat_specular
        try:
            yield
        finally:
            m.light_dir[:], m.light_diffuse[:], m.vis.headlight.ambient = now
            m.mat_specular[:] = spec

    # ------------------------------------------------------------------ each frame
    def flicker_gain(self, t_s: float) -> float:
        """The lights' intensity factor at time ``t_s`` [s] (1 without flicker)."""
        p = self.params
        if self.name != "flicker":
            return 1.0
        w = 2 * math.pi * p["flicker_hz"] * t_s + p["flicker_phase"]
        return max(0.15, 1.0 + p["flicker_amp"] * math.sin(w))

    def occluder_position(self, t_s: float, anchor: np.ndarray) -> np.ndarray:
        """(3,) [m] the box's centre at ``t_s`` [s] (``PARKED`` before it enters and
        after it has gone), over ``anchor`` (3,) [m]."""
        p = self.params
        s = -OCCLUDER_START_M + p["occluder_speed_m_s"] * (t_s - p["occluder_t0_s"])
        if t_s < p["occluder_t0_s"] or s > OCCLUDER_START_M:
            return PARKED.copy()
        h = p["occluder_heading_rad"]
        along = np.array([math.cos(h), math.sin(h), 0.0])
        across = np.array([-math.sin(h), math.cos(h), 0.0])
        return (
            np.asarray(anchor, float)
            + s * along
            + p["occluder_offset_m"] * across
            + [
                0.0,
                0.0,
                self.height_m,
            ]
        )

    def before_render(self, m: mujoco.MjModel, d: mujoco.MjData, t_s: float, anchor) -> None:
        """Flicker: the lights at ``t_s``; occluder: the box over ``anchor`` (3,) at ``t_s``."""
        if self.name == "flicker" and self._applied is not None:
            g = self.flicker_gain(t_s)
            m.light_diffuse[:] = self._applied[0] * g
            m.vis.headlight.ambient = self._applied[1] * g
        elif self.name == "occluder":
            mid = m.body_mocapid[m.body(OCCLUDER_BODY).id]
            d.mocap_pos[mid] = self.occluder_position(t_s, anchor)
            h = self.params["occluder_heading_rad"]
            d.mocap_quat[mid] = [math.cos(h / 2), 0.0, 0.0, math.sin(h / 2)]
            mujoco.mj_kinematics(m, d)

    def after_render(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """The occluder parked again (scoring renders and teaching never see it)."""
        if self.name == "occluder":
            d.mocap_pos[m.body_mocapid[m.body(OCCLUDER_BODY).id]] = PARKED
            mujoco.mj_kinematics(m, d)

    def frame(self, img: np.ndarray, t_s: float, *, stream: int = 0) -> np.ndarray:
        """The camera's part of the preset on an (H, W, 3) uint8 RGB frame taken at
        ``t_s`` [s] by camera ``stream`` (the image itself when the preset has none)."""
        if not self.has_image_effects:
            return img
        rng = np.random.default_rng((self.seed, 23, int(stream), int(round(t_s * 1e3))))
        return image_effects(img, self.params, rng)
