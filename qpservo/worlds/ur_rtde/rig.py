"""The rough first camera guess of a real cell, from the task file.

Each camera's approximate centre, look-at point and focal length [px] (``hardware.cameras``)
give a pinhole ``K [R | t]`` through :func:`qpservo.model.camera.look_at` (principal point
at the image centre, square pixels, the world's up is the image's up). What is not given
comes from the task's simulated rig (``scene``: look-at point, distance, elevation,
baseline, vertical field of view), placed as the simulator places its cameras.
"""

from __future__ import annotations

import math

import numpy as np

from qpservo.model.camera import SIDES, PinholeCamera, look_at
from qpservo.settings.hardware import HardwareSettings
from qpservo.settings.scene import SceneSettings


def scene_rig(scene: SceneSettings) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(centre (3,), look-at (3,)) [m] per side of the simulated rig: the rig's centre
    ``camera_distance_m`` from the look-at point, ``camera_elevation_deg`` above it, on the
    robot's -y side; the two cameras ``baseline_m`` apart along x."""
    look = np.array(scene.look_at_m, float)
    el = math.radians(scene.camera_elevation_deg)
    d = scene.camera_distance_m
    centre = look + np.array([0.0, -d * math.cos(el), d * math.sin(el)])
    return {
        s: (centre + np.array([sgn * scene.baseline_m / 2, 0.0, 0.0]), look)
        for s, sgn in zip(SIDES, (-1.0, 1.0), strict=True)
    }


def focal_from_fovy(fovy_deg: float, height_px: int) -> float:
    """Focal length [px] of a vertical field of view ``fovy_deg`` over ``height_px``."""
    return 0.5 * height_px / math.tan(math.radians(fovy_deg) / 2)


def camera_guesses(
    hw: HardwareSettings, scene: SceneSettings, image_size: tuple[int, int]
) -> dict[str, PinholeCamera]:
    """The guessed camera per side (given values first, the simulated rig's otherwise)."""
    w, h = image_size
    rig = scene_rig(scene)
    f_default = focal_from_fovy(scene.camera.fovy_deg, h)
    out = {}
    for s in SIDES:
        dev = hw.cameras[s]
        eye = np.array(dev.position_m if dev.position_m is not None else rig[s][0], float)
        target = np.array(dev.look_at_m if dev.look_at_m is not None else rig[s][1], float)
        if np.linalg.norm(target - eye) < 1e-3:
            raise ValueError(
                f"hardware.cameras.{s}: position_m and look_at_m are the same point; "
                "look_at_m is a point the camera looks at"
            )
        f = dev.f_px if dev.f_px is not None else f_default
        out[s] = look_at(eye, target, f_px=f, width=w, height=h)
    return out


def projection_guesses(
    hw: HardwareSettings, scene: SceneSettings, image_size: tuple[int, int]
) -> dict[str, np.ndarray]:
    """``M`` (3, 4) per side, scaled so ``||p3|| = 1`` (``look_at`` builds it so)."""
    return {s: cam.M for s, cam in camera_guesses(hw, scene, image_size).items()}
