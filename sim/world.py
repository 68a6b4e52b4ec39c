"""The simulated peg-in-hole world: a MuJoCo UR3e holding a peg over a fixture, seen by two
fixed cameras.

``open_world(task, seed=..., trial=...)`` returns a ``World`` that implements qpservo's
``Robot``, ``StereoCamera``, ``Clock`` and ``WorldBackend`` protocols (duck-typed), plus
sim-only extras for scoring and baselines (``truth()``, ``true_projection()``,
``segmentation()``, ``success()``), which the controller must never read.

``World`` is a facade over four parts, each its own module: the trial drawn from the seed
(:mod:`sim.trial`), the arm's servos, gripper and kinematics (:mod:`sim.arm`), the cameras
(:mod:`sim.cameras`) and the contact monitor with the success test (:mod:`sim.scoring`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering (libegl1, libgl1-mesa-dri)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from qpservo.interfaces import CameraGuess, SuccessReport, Truth  # noqa: E402
from relations.names import VIEWS  # noqa: E402
from sim import scene as sc  # noqa: E402
from sim import scoring  # noqa: E402
from sim import trial as trials
from sim.arm import Arm, urdf_speed_limits  # noqa: E402
from sim.cameras import Cameras  # noqa: E402
from sim.ids import SceneIds  # noqa: E402
from sim.lighting import SceneBase  # noqa: E402
from sim.scene_lighting import SceneLighting, add_occluder  # noqa: E402
from sim.scoring import ContactMonitor  # noqa: E402
from sim.trial import HOME_Q, down_rotation  # noqa: E402

SIDES = VIEWS
__all__ = ["HOME_Q", "World", "down_rotation", "open_world"]


class World:
    """MuJoCo peg-in-hole world (see module docstring). Not thread-safe."""

    def __init__(
        self,
        task,
        *,
        seed: int = 0,
        trial: int | None = None,
        image_size: tuple[int, int] | None = None,
        randomize: bool = True,
    ) -> None:
        self.task = task
        scene = task.scene
        _check_task(task)
        if image_size is None:
            image_size = (scene.camera.width, scene.camera.height)
        w, h = (int(x) for x in image_size)
        if w <= 0 or h <= 0:
            raise ValueError(f"image_size must be positive (width, height), got {image_size}")
        self._size = (w, h)
        self._randomize = randomize
        self.urdf_path = str(sc.URDF_PATH)
        self.peg = sc.peg_geometry(task.peg.shape, task.peg.size_m, task.peg.length_m)
        # radial play of the peg's axis inside the hole (flat to flat) [m]
        self.clearance_m = sc.inradius(task.hole.shape, task.hole.size_m) - sc.inradius(
            task.peg.shape, task.peg.size_m
        )
        if self.clearance_m <= 0:
            raise ValueError(
                f"the {task.peg.shape} peg ({task.peg.size_m} m) does not fit the hole "
                f"({task.hole.size_m} m): make hole.size_m larger than peg.size_m"
            )
        nominal = self._nominal_layout(trial)
        spec, self._fixture = sc.build_spec(task, nominal, image_size=self._size)
        add_occluder(spec, scene.lighting.preset)
        self.model = spec.compile()
        self._scene_base = SceneBase.of(self.model)
        self.data = mujoco.MjData(self.model)
        self.ids = SceneIds.of(self.model)
        dt = self.model.opt.timestep
        self._nsub = max(1, round(1.0 / (scene.control_hz * dt)))
        self._period = self._nsub * dt
        self._make_parts(randomize)
        self.reset(seed, trial)

    def _make_parts(self, randomize: bool) -> None:
        """The arm, the cameras, the contact monitor and the trial draw over the model."""
        scene = self.task.scene
        self.arm = Arm(
            self.model,
            self.data,
            self.ids,
            qd_max=urdf_speed_limits(self.urdf_path),
            accel_limit_rad_s2=scene.accel_limit_rad_s2,
            peg_length_m=self.peg.length,
        )
        self.cameras = Cameras(
            self.model, self.data, self.ids, image_size=self._size, shadows=scene.shadows
        )
        self.monitor = ContactMonitor(self)
        cam_base = {
            s: (
                self.model.cam_pos[self.ids.cam[s]].copy(),
                self.model.cam_quat[self.ids.cam[s]].copy(),
            )
            for s in SIDES
        }
        self._draw = trials.TrialDraw(
            self.task,
            jitter=randomize,
            rim_z_m=self._fixture["top"],
            fk=self.arm.fk_tcp,
            ik=self.arm.ik,
            cam_base=cam_base,
        )

    def _nominal_layout(self, trial: int | None) -> sc.Layout:
        """Layout without jitter (for compiling; reset() moves things afterwards)."""
        scene = self.task.scene
        look = np.array(scene.look_at_m, float)
        el = math.radians(scene.camera_elevation_deg)
        d = scene.camera_distance_m
        centre = look + np.array([0.0, -d * math.cos(el), d * math.sin(el)])
        cams = []
        for s, sgn in zip(SIDES, (-1.0, 1.0), strict=True):
            pos = centre + np.array([sgn * scene.baseline_m / 2, 0.0, 0.0])
            cams.append(sc.CameraPose(s, pos, sc.look_at(pos, look)))
        lights = tuple(
            sc.Light(np.array(L.direction, float), L.intensity, L.castshadow) for L in scene.lights
        )
        return sc.Layout(
            hole_pos=np.array([look[0], look[1], 0.0]),
            hole_yaw=0.0,
            q0=HOME_Q.copy(),
            cameras=tuple(cams),
            lights=lights,
        )

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int = 0, trial: int | None = None) -> None:
        """Start a new episode. ``trial`` is 1-based into ``task.scene.trials`` (the paper's
        Trials 1-3); ``None`` draws a random configuration from the seed. With
        ``randomize`` (the default) the seeded jitter of ``scene.randomization`` is added."""
        self.seed, self.trial = seed, trial
        tr = self._draw.draw(seed, trial, peg_length_m=self.peg.length)
        trials.apply(tr, self.model, self.ids, self.task.scene.look_at_m)
        m = self.model
        self.lighting = SceneLighting.for_episode(
            self.task.scene.lighting, seed, n_lights=m.nlight, height_m=0.04
        )
        self.lighting.apply(
            m, self._scene_base, light_dir=m.light_dir.copy(), light_diffuse=m.light_diffuse.copy()
        )
        self.trial_name = tr.name
        self.hole_yaw = tr.hole_yaw
        self.hole_xy = tr.hole_xy.copy()
        self.q0 = tr.q0.copy()
        self.true_peg_point_offset = tr.true_peg_point_offset
        self.peg_point_offset_guess = tr.peg_point_offset_guess
        self.arm.start(tr.q0)
        self._t0 = self.data.time
        self.monitor.reset()

    # ------------------------------------------------------------------ kinematics helpers
    def nominal_peg_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sim-side helper (tests, scripted motions): the nominal peg point (3,) and the tool
        rotation (3, 3) at configuration q, from MuJoCo's kinematics."""
        return self.arm.fk_tcp(q)

    def fk_tcp(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The nominal peg point (3,) [m] and the tool rotation (3, 3) at ``q`` (MuJoCo)."""
        return self.arm.fk_tcp(q)

    def ik(self, p: np.ndarray, R: np.ndarray, q_init: np.ndarray) -> np.ndarray:
        """Sim-side helper: joint values (6,) putting the nominal peg point at ``p`` with tool
        rotation ``R``, by damped least squares from ``q_init``."""
        return self.arm.ik(p, R, q_init)

    # ------------------------------------------------------------------ Robot
    @property
    def dof(self) -> int:
        return 6

    @property
    def joint_names(self) -> tuple[str, ...]:
        return sc.JOINTS

    @property
    def q_min(self) -> np.ndarray:
        return self.arm.q_min

    @property
    def q_max(self) -> np.ndarray:
        return self.arm.q_max

    @property
    def qd_max(self) -> np.ndarray:
        return self.arm.qd_max

    def joint_positions(self) -> np.ndarray:
        return self.arm.joint_positions()

    def joint_velocities(self) -> np.ndarray:
        return self.arm.joint_velocities()

    def command_joint_velocity(self, qd: np.ndarray) -> None:
        self.arm.command(qd)

    def stop(self, deceleration_rad_s2: float) -> None:
        """Ramp every joint to rest at ``deceleration_rad_s2`` [rad/s^2] (``speedStop``)."""
        self.arm.stop(deceleration_rad_s2)

    def contact_force_N(self) -> float:
        """The robot's contact-force signal [N]: the peg-fixture normal force (the
        simulator's analogue of a UR's TCP force; ``ForceSensing``)."""
        return float(self.monitor.last_force)

    def set_gripper(self, closed: bool) -> None:
        """Close: fingers close and, if the peg sits between them, it is welded to the
        gripper. Open: the weld is switched off and the fingers open."""
        self.arm.set_gripper(closed)

    def grasp(self) -> None:
        self.set_gripper(True)

    def release(self) -> None:
        self.set_gripper(False)

    @property
    def grasped(self) -> bool:
        return self.arm.grasped

    @property
    def protective_stop(self) -> bool:
        """True once the peg-fixture force exceeded ``scene.protective_stop_N``; the arm then
        holds still and ignores velocity commands until ``reset()``."""
        return self.arm.stopped

    # ------------------------------------------------------------------ Clock
    @property
    def control_period_s(self) -> float:
        return self._period

    @property
    def physics_dt(self) -> float:
        return float(self.model.opt.timestep)

    def now(self) -> float:
        return float(self.data.time - self._t0)

    def tick(self) -> float:
        """Advance one control period of physics; return the new time [s]."""
        self.step_physics(self._nsub)
        return self.now()

    def step_physics(self, n: int = 1) -> None:
        self.arm.step(n, self.monitor.after_step)

    def mark_insertion_started(self) -> None:
        """The runner calls this when its insertion phase begins; peg-fixture contact after
        this (or after the peg point passes the rim) no longer counts as a collision."""
        self.monitor.mark_insertion_started()

    # ------------------------------------------------------------------ cameras
    @property
    def image_size(self) -> tuple[int, int]:
        return self._size

    def render(self, side: str) -> np.ndarray:
        """One camera's image, (H, W, 3) uint8 RGB, under the scene's lighting preset."""
        t, L = self.now(), self.lighting
        L.before_render(self.model, self.data, t, [*self.hole_xy, self._fixture["top"]])
        try:
            img = self.cameras.render(side)
        finally:
            L.after_render(self.model, self.data)
        return L.frame(img, t, stream=SIDES.index(side))

    def capture(self) -> tuple[np.ndarray, np.ndarray]:
        return self.render("left"), self.render("right")

    def capture_regions(
        self, regions: Mapping[str, tuple[int, int, int, int] | None]
    ) -> tuple[np.ndarray, np.ndarray]:
        """``capture`` read out only inside each view's box (x0, y0, x1, y1) [px], 0 outside
        (``qpservo.interfaces.RegionCamera``); a view whose box is None is whole."""
        boxes = [regions.get(s) for s in VIEWS]
        left, right = (
            self.render(s) if b is None else self.cameras.render_region(s, b)
            for s, b in zip(VIEWS, boxes, strict=True)
        )
        return left, right

    def render_overview(self, size: tuple[int, int] = (800, 600)) -> np.ndarray:
        return self.cameras.render_overview(size)

    def segmentation(self, side: str, *, supersample: int = 1) -> dict[str, np.ndarray]:
        """Per-object masks (see :meth:`sim.cameras.Cameras.segmentation`)."""
        return self.cameras.segmentation(side, supersample=supersample)

    def true_projection(self, side: str) -> np.ndarray:
        """The true 3x4 pixel projection of a camera (scoring and the calibrated baseline)."""
        return self.cameras.true_projection(side)

    def project(self, side: str, p: np.ndarray) -> np.ndarray:
        """Pixel (u, v) of a base-frame point through the true camera, shape (2,)."""
        return self.cameras.project(side, p)

    def move_camera(self, side: str, *, pan_deg: float = 0.0, shift_m=(0.0, 0.0, 0.0)) -> None:
        """Bump a camera mid-episode (fault injection; the controller is not told): pan by
        ``pan_deg`` about the vertical, shift by ``shift_m`` (3,) [m]. Truth follows."""
        self.cameras.move(side, pan_rad=math.radians(pan_deg), shift_m=shift_m)

    def initial_camera_guess(self, *, seed: int, guess: CameraGuess) -> dict[str, np.ndarray]:
        """The adaptive law's start: the true cameras perturbed by ``guess`` (seeded)."""
        return self.cameras.initial_camera_guess(seed=seed, guess=guess)

    def set_marker(self, pos: np.ndarray | None) -> None:
        """Show a 5 mm blue sphere at ``pos`` (3,) [m] in the base frame, or hide it (None)."""
        p = np.array([0.0, 0.0, -10.0]) if pos is None else np.asarray(pos, float)
        self.data.mocap_pos[self.model.body_mocapid[self.ids.marker_body]] = p
        mujoco.mj_kinematics(self.model, self.data)

    # ------------------------------------------------------------------ ground truth
    def truth(self) -> Truth:
        return scoring.truth(self)

    def success(self, *, settle: bool = True) -> SuccessReport:
        """Score the episode (see :func:`sim.scoring.success`)."""
        return scoring.success(self, settle=settle)

    def place_peg(self, pos: np.ndarray, *, tilt_rad: float = 0.0) -> None:
        """Test helper: put the (released) peg with its bottom-face centre at ``pos``, its
        axis vertical (or tilted about x), at rest."""
        m, d, ids = self.model, self.data, self.ids
        d.eq_active[ids.weld] = 0
        self.arm.grasped = False
        d.ctrl[ids.act_fingers] = sc.FINGER_OPEN
        R = trials.rotation(np.array([1.0, 0, 0]), math.pi + tilt_rad)  # peg z (top->bottom) down
        R = trials.rotation(np.array([0, 0, 1.0]), self.hole_yaw) @ R
        centre = np.asarray(pos, float) - R[:, 2] * self.peg.length / 2
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, R.ravel())
        d.qpos[ids.peg_free_q : ids.peg_free_q + 3] = centre
        d.qpos[ids.peg_free_q + 3 : ids.peg_free_q + 7] = q
        d.qvel[ids.peg_free_v : ids.peg_free_v + 6] = 0.0
        self.arm.released_at = d.time
        mujoco.mj_forward(m, d)

    def close(self) -> None:
        self.cameras.close()

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _check_task(task) -> None:
    """A task the simulated cell can build, or ValueError saying what to change."""
    scene = task.scene
    if task.hole.length_m < scene.success.depth_m:
        raise ValueError(
            f"hole depth {task.hole.length_m} m is less than the required insertion depth "
            f"{scene.success.depth_m} m: deepen hole.length_m or lower scene.success.depth_m"
        )
    if task.peg.shape != task.hole.shape:
        raise ValueError(f"peg shape {task.peg.shape!r} != hole shape {task.hole.shape!r}")


def open_world(
    task,
    *,
    seed: int = 0,
    trial: int | None = None,
    image_size: tuple[int, int] | None = None,
    randomize: bool = True,
) -> World:
    """Entry point ``qpservo.worlds:sim``. ``task``: a ``qpservo.task.spec.Task`` or a YAML path.
    ``trial`` is 1-based (``None``: random configuration from ``seed``)."""
    if isinstance(task, str | Path):
        from qpservo.task.spec import Task

        task = Task.from_yaml(task)
    return World(task, seed=seed, trial=trial, image_size=image_size, randomize=randomize)
