"""The simulated eye-in-hand world: a MuJoCo UR3e with a wrist RGB-D camera over a
refuelling port on a car-body panel (scene: ``sim.port_scene``).

``open_port_world(task, seed=...)`` returns a :class:`PortWorld` implementing qpservo's
``Robot``, ``RGBDCamera`` and ``Clock`` protocols (duck-typed), plus sim-only extras for
teaching and scoring (``desired_q``, ``render_at``, ``truth()``, ``region_mask()``), which
the controller never reads. Control is UR ``speedj``-like, as in ``sim.world``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from qpservo.task.port import desired_pose, pose_error, start_pose  # noqa: E402
from sim import port_scene as ps  # noqa: E402
from sim.lighting import SceneBase  # noqa: E402
from sim.scene import JOINTS, KP, URDF_PATH  # noqa: E402
from sim.scene_lighting import SceneLighting, add_occluder  # noqa: E402

HOME_Q = np.array([math.pi / 2, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0])


@dataclass(frozen=True)
class PortTruth:
    """Ground truth (scoring only): the camera pose against the desired one."""

    time_s: float
    T_wc: np.ndarray  # (4, 4) camera pose [m]
    T_wc_star: np.ndarray  # (4, 4) desired camera pose
    error: dict[str, float]  # lateral_mm, depth_mm, yaw_deg, tilt_deg


class PortWorld:
    """MuJoCo eye-in-hand world (see module docstring). Not thread-safe."""

    def __init__(self, task, *, seed: int = 0, image_size: tuple[int, int] | None = None):
        self.task = task
        cam = task.scene.camera
        w, h = image_size or (cam.width, cam.height)
        if w <= 0 or h <= 0:
            raise ValueError(f"image_size must be positive (width, height), got {image_size}")
        self._size = (int(w), int(h))
        self.urdf_path = str(URDF_PATH)
        self.camera_frame = cam.frame
        spec = ps.build_port_spec(task, image_size=self._size)
        add_occluder(spec, task.scene.lighting.preset)
        self.model = spec.compile()
        self._scene_base = SceneBase.of(self.model)
        self.data = mujoco.MjData(self.model)
        self._ik_data = mujoco.MjData(self.model)
        m = self.model
        self._qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in JOINTS])
        self._vadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in JOINTS])
        self._act_pos = np.array([m.actuator(f"{j}_pos").id for j in JOINTS])
        self._act_vel = np.array([m.actuator(f"{j}_vel").id for j in JOINTS])
        jid = [m.joint(j).id for j in JOINTS]
        self.q_min, self.q_max = m.jnt_range[jid, 0].copy(), m.jnt_range[jid, 1].copy()
        self.qd_max = np.array([math.pi] * 3 + [2 * math.pi] * 3)  # URDF <limit velocity>
        self._cam_body = m.body(cam.frame).id
        self._cam = m.camera("wrist").id
        self._port = m.body_mocapid[m.body("port").id]
        self._top_geoms = [m.geom(n).id for n in ps.PORT_TOP_GEOMS if _has_geom(m, n)]
        dt = m.opt.timestep
        self._nsub = max(1, round(1.0 / (task.scene.control_hz * dt)))
        self._period = self._nsub * dt
        self._renderers: dict[str, mujoco.Renderer] = {}
        self._vopt = mujoco.MjvOption()
        self._vopt.geomgroup[:] = [1, 1, 1, 0, 0, 0]
        self._vopt.sitegroup[:] = [0] * 6
        self.reset(seed)

    # ------------------------------------------------------------------ episode set-up
    def reset(self, seed: int = 0) -> None:
        """Draw the port's pose on the panel and the start pose (seeded); desired pose
        ``desired_distance_m`` above the port along its axis."""
        t, pn = self.task, self.task.scene.panel
        rng = np.random.default_rng(seed)
        self.seed = seed
        xy = np.array(pn.centre_xy_m) + rng.uniform(-1, 1, 2) * pn.port_region_m
        yaw = math.radians(rng.uniform(-pn.port_yaw_deg, pn.port_yaw_deg))
        T_wp = np.eye(4)
        T_wp[:3, :3] = _rz(yaw)
        T_wp[:3, 3] = [xy[0], xy[1], pn.top_z_m + ps.RING_HEIGHT]
        self.T_wp = T_wp
        self.lighting = SceneLighting.for_episode(
            t.scene.lighting, seed, n_lights=self.model.nlight, height_m=0.04
        )
        self.lighting.apply(self.model, self._scene_base)
        d = self.data
        d.mocap_pos[self._port] = T_wp[:3, 3]
        d.mocap_quat[self._port] = [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]
        z = t.desired_distance_m
        self.T_wc_star = T_wp @ desired_pose(z)
        st = t.start
        T0 = T_wp @ start_pose(
            int(rng.integers(2**31)),
            z_star=z,
            lateral_m=st.lateral_m,
            depth_m=st.depth_m,
            yaw_deg=st.yaw_deg,
            tilt_deg=st.tilt_deg,
        )
        guess = HOME_Q.copy()
        guess[0] += math.atan2(xy[1], xy[0]) - math.atan2(-0.354, 0.131)
        guess[5] += yaw
        self.desired_q = self._ik_any(self.T_wc_star, (guess, HOME_Q))
        self.q0 = self._ik_any(T0, (self.desired_q, guess))
        m = self.model
        mujoco.mj_resetData(m, d)
        d.mocap_pos[self._port] = T_wp[:3, 3]
        d.mocap_quat[self._port] = [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]
        d.qpos[self._qadr] = self.q0
        mujoco.mj_forward(m, d)
        self._tune_servos()
        self._q_ref, self._qd_ref, self._qd_cmd = self.q0.copy(), np.zeros(6), np.zeros(6)
        d.ctrl[self._act_pos] = self.q0
        d.ctrl[self._act_vel] = 0.0
        self._t0 = d.time

    def _tune_servos(self) -> None:
        m, d = self.model, self.data
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        for k, (av, va) in enumerate(zip(self._act_vel, self._vadr, strict=True)):
            kv = 2.0 * math.sqrt(KP[k] * M[va, va])
            m.actuator_gainprm[av, 0] = kv
            m.actuator_biasprm[av, 2] = -kv

    def camera_pose(self, q: np.ndarray | None = None) -> np.ndarray:
        """Sim-side: the camera's (4, 4) pose (OpenCV axes) now, or at ``q`` (MuJoCo FK)."""
        d = self.data
        if q is not None:
            d = self._ik_data
            d.qpos[self._qadr] = q
            mujoco.mj_kinematics(self.model, d)
        T = np.eye(4)
        T[:3, :3] = d.xmat[self._cam_body].reshape(3, 3)
        T[:3, 3] = d.xpos[self._cam_body]
        return T

    def ik_camera(self, T_wc: np.ndarray) -> np.ndarray:
        """Sim-side (benchmarks, teaching): joint values (6,) putting the camera at the pose
        ``T_wc`` (4, 4), started from the desired configuration."""
        return self._ik_any(np.asarray(T_wc, float), (self.desired_q, HOME_Q))

    def _ik_any(self, T: np.ndarray, guesses) -> np.ndarray:
        """IK from the first initial guess that converges (RuntimeError if none does)."""
        err: RuntimeError | None = None
        for g in guesses:
            try:
                return self._ik(T, g)
            except RuntimeError as exc:
                err = exc
        assert err is not None
        raise RuntimeError(f"{err} from every initial guess: is the pose within reach?")

    def _ik(self, T: np.ndarray, q_init: np.ndarray) -> np.ndarray:
        """Damped least squares on the camera body's pose (MuJoCo kinematics)."""
        m, d = self.model, self._ik_data
        q = np.array(q_init, float)
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        e = np.ones(6)
        for _ in range(300):
            d.qpos[self._qadr] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            Rc = d.xmat[self._cam_body].reshape(3, 3)
            Re = T[:3, :3] @ Rc.T
            e_r = 0.5 * np.array([Re[2, 1] - Re[1, 2], Re[0, 2] - Re[2, 0], Re[1, 0] - Re[0, 1]])
            e = np.r_[T[:3, 3] - d.xpos[self._cam_body], e_r]
            if np.linalg.norm(e) < 1e-12:
                break
            mujoco.mj_jacBody(m, d, jp, jr, self._cam_body)
            J = np.vstack([jp, jr])[:, self._vadr]
            q = q + J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(6), e)
        if np.linalg.norm(e) > 1e-6 or np.any(q < self.q_min) or np.any(q > self.q_max):
            raise RuntimeError(
                f"IK for the camera pose did not converge (error {np.linalg.norm(e):.1e})"
            )
        return q

    # ------------------------------------------------------------------ Robot
    @property
    def dof(self) -> int:
        return 6

    def joint_positions(self) -> np.ndarray:
        return self.data.qpos[self._qadr].copy()

    def joint_velocities(self) -> np.ndarray:
        return self.data.qvel[self._vadr].copy()

    def command_joint_velocity(self, qd: np.ndarray) -> None:
        qd = np.asarray(qd, dtype=np.float64)
        if qd.shape != (6,) or not np.all(np.isfinite(qd)):
            raise ValueError(f"joint velocity command must be 6 finite numbers, got {qd}")
        self._qd_cmd = np.clip(qd, -self.qd_max, self.qd_max)

    def set_gripper(self, closed: bool) -> None:  # no gripper on this tool
        return None

    # ------------------------------------------------------------------ Clock
    @property
    def control_period_s(self) -> float:
        return self._period

    def now(self) -> float:
        return float(self.data.time - self._t0)

    def tick(self) -> float:
        m, d = self.model, self.data
        dt = m.opt.timestep
        amax = self.task.scene.accel_limit_rad_s2 * dt
        for _ in range(self._nsub):
            self._qd_ref += np.clip(self._qd_cmd - self._qd_ref, -amax, amax)
            q_next = np.clip(self._q_ref + self._qd_ref * dt, self.q_min, self.q_max)
            d.ctrl[self._act_pos] = self._q_ref
            d.ctrl[self._act_vel] = self._qd_ref
            mujoco.mj_step(m, d)
            self._q_ref = q_next
        mujoco.mj_kinematics(m, d)
        return self.now()

    # ------------------------------------------------------------------ camera
    @property
    def image_size(self) -> tuple[int, int]:
        return self._size

    @property
    def intrinsics(self) -> np.ndarray:
        """(3, 3) K of the wrist camera [px] (pixel centres on integers)."""
        w, h = self._size
        f = 0.5 * h / math.tan(math.radians(self.model.cam_fovy[self._cam]) / 2)
        return np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])

    def _renderer(self, key: str) -> mujoco.Renderer:
        r = self._renderers.get(key)
        if r is None:
            w, h = self._size
            r = mujoco.Renderer(self.model, height=h, width=w)
            r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = True
            if key == "depth":
                r.enable_depth_rendering()
            elif key == "seg":
                r.enable_segmentation_rendering()
            self._renderers[key] = r
        return r

    def _render(self, key: str, data=None) -> np.ndarray:
        r = self._renderer(key)
        r.update_scene(
            self.data if data is None else data, camera=self._cam, scene_option=self._vopt
        )
        return r.render()

    def capture_rgbd(self) -> tuple[np.ndarray, np.ndarray]:
        """The wrist camera's (H, W, 3) uint8 RGB image and (H, W) depth [m] along z,
        under the scene's lighting preset at this time (``sim.scene_lighting``)."""
        t, L = self.now(), self.lighting
        L.before_render(self.model, self.data, t, self.T_wp[:3, 3])
        try:
            depth = self._render("depth").astype(np.float64)
            rgb = self._render("rgb")
        finally:
            L.after_render(self.model, self.data)
        noise = self.task.scene.camera.depth_noise_m
        if noise > 0:
            rng = np.random.default_rng(int(t * 1e3) + self.seed)
            depth = depth + rng.normal(scale=noise, size=depth.shape)
        return L.frame(rgb, t), depth

    def render_at(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sim-side (teaching): RGB and depth the camera would see at configuration q."""
        d = self._ik_data
        d.qpos[:] = self.data.qpos
        d.mocap_pos[:] = self.data.mocap_pos
        d.mocap_quat[:] = self.data.mocap_quat
        d.qpos[self._qadr] = q
        mujoco.mj_forward(self.model, d)
        return self._render("rgb", d), self._render("depth", d).astype(np.float64)

    def desired_view(self) -> tuple[np.ndarray, np.ndarray]:
        """The RGB-D frame at the desired pose (teaching, as the paper's Fig. 8), under
        the scene's nominal light: the goal is taught once, in the workshop's light."""
        with self.lighting.nominal(self.model):
            return self.render_at(self.desired_q)

    def region_mask(self, q: np.ndarray | None = None) -> np.ndarray:
        """Sim-side truth: (H, W) bool mask of the port's top face (ring + hinge)."""
        d = None
        if q is not None:
            self.render_at(q)
            d = self._ik_data
        seg = self._render("seg", d)
        return (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & np.isin(
            seg[..., 0], self._top_geoms
        )

    def render_overview(self, size: tuple[int, int] = (640, 480)) -> np.ndarray:
        r = mujoco.Renderer(self.model, height=size[1], width=size[0])
        try:
            r.update_scene(self.data, camera="overview", scene_option=self._vopt)
            return r.render()
        finally:
            r.close()

    # ------------------------------------------------------------------ truth
    def truth(self) -> PortTruth:
        T = self.camera_pose()
        Tp = np.linalg.inv(self.T_wp)
        return PortTruth(self.now(), T, self.T_wc_star, pose_error(Tp @ T, Tp @ self.T_wc_star))

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    def __enter__(self) -> PortWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _has_geom(m, name: str) -> bool:
    try:
        m.geom(name)
    except KeyError:
        return False
    return True


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def open_port_world(task, *, seed: int = 0, image_size=None, **_: object) -> PortWorld:
    """Entry point ``qpservo.worlds:sim_port``. ``task``: an ``EyeInHandTask`` or a path."""
    if isinstance(task, str | Path):
        from qpservo.task.eye_in_hand import EyeInHandTask

        task = EyeInHandTask.from_yaml(task)
    return PortWorld(task, seed=seed, image_size=image_size)
