"""One episode's configuration, drawn from the seed: hole pose, start pose, camera and light
jitter, the controller's guess of the peg point; and its application to the model.

``trial`` is 1-based into ``task.scene.trials`` (the paper's Trials 1-3); ``None`` draws a
random start from ``scene.randomization``'s start ranges. With ``jitter`` the seeded
amplitudes of ``scene.randomization`` are added on top. The draws happen in a fixed order,
so a seed gives the same episode whatever is asked of it afterwards.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from relations.names import VIEWS
from sim import scene as sc
from sim.ids import SceneIds

HOME_Q = np.array([math.pi / 2, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0])

Fk = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
Ik = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def rand_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix (3, 3) about ``axis`` (unit) by ``angle`` [rad]."""
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, np.asarray(axis, float), angle)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    return R.reshape(3, 3)


def down_rotation(yaw: float = 0.0) -> np.ndarray:
    """Tool rotation with z pointing down and x along world -x rotated by ``yaw``."""
    R = np.array([[-1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]])
    return rotation(np.array([0, 0, 1.0]), yaw) @ R


@dataclass(frozen=True)
class Trial:
    name: str
    q0: np.ndarray  # (6,) start configuration [rad]
    hole_xy: np.ndarray  # (2,) fixture position on the table [m]
    hole_yaw: float  # fixture yaw [rad]
    cameras: dict[str, tuple[np.ndarray, np.ndarray]]  # side -> (position (3,), R (3, 3))
    lights: tuple[tuple[np.ndarray, float], ...]  # (direction (3,), intensity)
    true_peg_point_offset: np.ndarray  # (3,) in the tool frame [m]
    peg_point_offset_guess: np.ndarray  # (3,) what the controller is told [m]


class TrialDraw:
    """Draws :class:`Trial` s of a task (see the module docstring)."""

    def __init__(self, task, *, jitter: bool, rim_z_m: float, fk: Fk, ik: Ik, cam_base) -> None:
        self.task, self.jitter, self.rim_z = task, jitter, rim_z_m
        self.fk, self.ik = fk, ik
        self.cam_base = cam_base  # side -> (nominal position (3,), quaternion (4,))

    def draw(self, seed: int, trial: int | None, *, peg_length_m: float) -> Trial:
        scene = self.task.scene
        amp = scene.randomization
        rng = np.random.default_rng(seed)

        def u(a: float, n: int | None = None):
            draw = rng.uniform(-1.0, 1.0, n)
            return draw * a if self.jitter else draw * 0.0

        if trial is not None:
            name, hole_xy, q0, yaw_rel = self._preset(trial)
        else:
            name, hole_xy, q0, yaw_rel = self._random_start(rng, seed)
        hole_xy = hole_xy + u(amp.hole_xy_m, 2)
        yaw_jit = float(u(amp.hole_yaw_rad))
        start_jit = u(amp.start_m, 3)
        if self.jitter and np.any(start_jit):
            p0, R0 = self.fk(q0)
            q0 = self.ik(p0 + start_jit, R0, q0)
        cameras = {
            s: self._camera(s, u(amp.camera_pos_m, 3), u(amp.camera_rot_rad, 2)) for s in VIEWS
        }
        lights = tuple(self._light(L, rng, u) for L in scene.lights)
        # peg-point offset guess: true offset + an error of the configured size
        err = self.task.controller.peg_offset_error_m
        true_offset = np.array([0.0, 0.0, sc.PEG_TOP + peg_length_m])
        guess = true_offset + err * rand_unit(rng)
        for a in (true_offset, guess):
            a.setflags(write=False)
        _, R_tcp = self.fk(q0)
        peg_yaw = math.atan2(R_tcp[1, 0], R_tcp[0, 0])  # tool x axis, horizontal when down
        return Trial(
            name, q0, hole_xy, peg_yaw + yaw_rel + yaw_jit, cameras, lights, true_offset, guess
        )

    def _preset(self, trial: int):
        scene, task = self.task.scene, self.task
        if not scene.trials:
            raise ValueError(f"task {task.name!r} has no scene.trials; pass trial=None")
        if not 1 <= trial <= len(scene.trials):
            raise ValueError(
                f"trial {trial} out of range: task {task.name!r} has trials "
                f"1..{len(scene.trials)} (1-based)"
            )
        ts = scene.trials[trial - 1]
        return ts.name, np.array(ts.hole_xy_m, float), np.array(ts.q0_rad, float), ts.hole_yaw_rad

    def _random_start(self, rng: np.random.Generator, seed: int):
        scene = self.task.scene
        amp = scene.randomization
        look = np.array(scene.look_at_m, float)
        rx, ry = scene.hole_region_m
        hole_xy = look[:2] + rng.uniform(-1, 1, 2) * [rx, ry]
        # the start beside or behind the hole, above the rim
        ang = rng.uniform(*amp.start_angle_rad)
        r = rng.uniform(*amp.start_radius_m)
        off = np.array([r * math.cos(ang), r * math.sin(ang), rng.uniform(*amp.start_height_m)])
        rim = np.r_[hole_xy, self.rim_z]
        q0 = self.ik(rim + off, down_rotation(), HOME_Q)
        return f"random-{seed}", hole_xy, q0, 0.0

    def _camera(self, side: str, dpos: np.ndarray, pan_tilt: np.ndarray):
        """Position and pan/tilt jitter about the nominal pose (no roll)."""
        pos0, quat0 = self.cam_base[side]
        R9 = np.zeros(9)
        mujoco.mju_quat2Mat(R9, quat0)
        R0 = R9.reshape(3, 3)
        pan, tilt = pan_tilt
        R = rotation(np.array([0, 0, 1.0]), pan) @ rotation(R0[:, 0], tilt) @ R0
        return pos0 + dpos, R

    def _light(self, L, rng: np.random.Generator, u) -> tuple[np.ndarray, float]:
        amp = self.task.scene.randomization
        dvec = np.array(L.direction, float)
        dvec = dvec / np.linalg.norm(dvec)
        if self.jitter and amp.light_dir_rad > 0:
            axis = np.cross(dvec, rand_unit(rng))
            dvec = rotation(axis / np.linalg.norm(axis), float(u(amp.light_dir_rad))) @ dvec
        else:
            rand_unit(rng)
        return dvec, max(0.0, L.intensity * (1.0 + float(u(amp.light_intensity))))


def apply(trial: Trial, model: mujoco.MjModel, ids: SceneIds, look_at_m) -> None:
    """Put the trial's fixture, cameras and lights into the model."""
    m, yaw = model, trial.hole_yaw
    m.body_pos[ids.fixture_body] = [trial.hole_xy[0], trial.hole_xy[1], 0.0]
    m.body_quat[ids.fixture_body] = [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]
    for s in VIEWS:
        pos, R = trial.cameras[s]
        m.cam_pos[ids.cam[s]] = pos
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, R.ravel())
        m.cam_quat[ids.cam[s]] = q
    look = np.array(look_at_m, float)
    for k, (dvec, inten) in enumerate(trial.lights):
        lid = m.light(f"light_{k}").id
        m.light_dir[lid] = dvec
        m.light_pos[lid] = look - 1.5 * dvec
        m.light_diffuse[lid] = [inten] * 3
