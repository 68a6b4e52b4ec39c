"""The simulated peg-in-hole world: a MuJoCo UR3e holding a peg over a fixture, seen by two
fixed cameras.

``open_world(task, seed=..., trial=...)`` returns a ``World`` that implements qpservo's
``Robot``, ``StereoCamera`` and ``Clock`` protocols (duck-typed), plus sim-only extras for
scoring and baselines (``truth()``, ``true_projection()``, ``segmentation()``,
``success()``), which the controller must never read.

Control is UR ``speedj``-like: the commanded joint velocity is approached under an
acceleration limit, integrated into a position reference, and tracked by stiff joint servos
(position + velocity feedback, gravity compensated), so the flange follows the reference
kinematics closely.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering (libegl1, libgl1-mesa-dri)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from qpservo.interfaces import CameraGuess, SuccessReport, Truth  # noqa: E402
from qpservo.model.camera import camera_from_matrix, perturbed  # noqa: E402
from relations.names import VIEWS
from sim import scene as sc  # noqa: E402

SIDES = VIEWS
HOME_Q = np.array([math.pi / 2, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0])


def _rand_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, np.asarray(axis, float), angle)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    return R.reshape(3, 3)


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
        if task.hole.length_m < scene.success.depth_m:
            raise ValueError(
                f"hole depth {task.hole.length_m} m is less than the required insertion depth "
                f"{scene.success.depth_m} m: deepen hole.length_m or lower scene.success.depth_m"
            )
        if task.peg.shape != task.hole.shape:
            raise ValueError(f"peg shape {task.peg.shape!r} != hole shape {task.hole.shape!r}")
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
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self._ik_data = mujoco.MjData(self.model)
        self._index()
        dt = self.model.opt.timestep
        self._nsub = max(1, round(1.0 / (scene.control_hz * dt)))
        self._period = self._nsub * dt
        self._renderers: dict[str, mujoco.Renderer] = {}
        self._vopt = mujoco.MjvOption()
        self._vopt.geomgroup[:] = [1, 1, 1, 0, 0, 0]
        self._vopt.sitegroup[:] = [0] * 6
        self.reset(seed, trial)

    # ------------------------------------------------------------------ set-up
    def _index(self) -> None:
        m = self.model
        self._qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in sc.JOINTS])
        self._vadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in sc.JOINTS])
        self._act_pos = np.array([m.actuator(f"{j}_pos").id for j in sc.JOINTS])
        self._act_vel = np.array([m.actuator(f"{j}_vel").id for j in sc.JOINTS])
        self._act_fingers = np.array([m.actuator(f"finger_{s}").id for s in SIDES])
        self.q_min = m.jnt_range[[m.joint(j).id for j in sc.JOINTS], 0].copy()
        self.q_max = m.jnt_range[[m.joint(j).id for j in sc.JOINTS], 1].copy()
        # speed limits from the URDF (<limit velocity>), the same numbers Pinocchio reads
        self.qd_max = self._urdf_speed_limits()
        self._peg_body = m.body("peg").id
        self._gripper_body = m.body("gripper").id
        self._tool_body = m.body("tool0").id
        self._fixture_body = m.body("fixture").id
        self._peg_free_q = m.jnt_qposadr[m.joint("peg_free").id]
        self._peg_free_v = m.jnt_dofadr[m.joint("peg_free").id]
        self._peg_site = m.site("peg_point").id
        self._tcp_site = m.site("peg_point_nominal").id
        self._hole_site = m.site("hole_point").id
        self._weld = m.equality("grasp").id
        self._marker_body = m.body("marker").id
        self._marker_geom = m.geom("marker_geom").id
        self._cam = {s: m.camera(s).id for s in SIDES}
        self._peg_geoms = {i for i in range(m.ngeom) if m.geom_bodyid[i] == self._peg_body}
        self._fixture_geoms = {i for i in range(m.ngeom) if m.geom_bodyid[i] == self._fixture_body}
        self._red_geoms = {
            i for i in self._fixture_geoms if m.geom(i).name.startswith("fixture_wall")
        }
        is_peg = np.zeros(m.ngeom, bool)
        is_peg[list(self._peg_geoms)] = True
        is_fix = np.zeros(m.ngeom, bool)
        is_fix[list(self._fixture_geoms)] = True
        self._is_peg, self._is_fix = is_peg, is_fix
        self._cam_base = {
            s: (m.cam_pos[self._cam[s]].copy(), m.cam_quat[self._cam[s]].copy()) for s in SIDES
        }

    def _urdf_speed_limits(self) -> np.ndarray:
        import xml.etree.ElementTree as ET

        root = ET.parse(self.urdf_path).getroot()
        lim: dict[str, float] = {}
        for j in root.iter("joint"):
            el = j.find("limit")
            if el is not None:
                lim[str(j.get("name"))] = float(el.get("velocity", "nan"))
        return np.array([lim[j] for j in sc.JOINTS])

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
        scene = self.task.scene
        m, d = self.model, self.data
        rng = np.random.default_rng(seed)
        self.seed, self.trial = seed, trial
        amp = scene.randomization
        jit = self._randomize

        def u(a: float, n: int | None = None):
            draw = rng.uniform(-1.0, 1.0, n)
            return draw * a if jit else draw * 0.0

        look = np.array(scene.look_at_m, float)
        if trial is not None:
            if not scene.trials:
                raise ValueError(f"task {self.task.name!r} has no scene.trials; pass trial=None")
            if not 1 <= trial <= len(scene.trials):
                raise ValueError(
                    f"trial {trial} out of range: task {self.task.name!r} has trials "
                    f"1..{len(scene.trials)} (1-based)"
                )
            ts = scene.trials[trial - 1]
            hole_xy = np.array(ts.hole_xy_m, float)
            q0 = np.array(ts.q0_rad, float)
            yaw_rel = ts.hole_yaw_rad
            name = ts.name
        else:
            rx, ry = scene.hole_region_m
            hole_xy = look[:2] + rng.uniform(-1, 1, 2) * [rx, ry]
            # start 8-15 cm from the hole, 8-12 cm above the rim, beside or behind it
            ang = rng.uniform(-0.15 * math.pi, 1.15 * math.pi)
            r = rng.uniform(0.06, 0.10)
            off = np.array([r * math.cos(ang), r * math.sin(ang), rng.uniform(0.08, 0.12)])
            rim = np.r_[hole_xy, self._fixture["top"]]
            q0 = self._ik(rim + off, sc_down_rotation(), HOME_Q)
            yaw_rel = 0.0
            name = f"random-{seed}"
        hole_xy = hole_xy + u(amp.hole_xy_m, 2)
        yaw_jit = float(u(amp.hole_yaw_rad))
        start_jit = u(amp.start_m, 3)
        if jit and np.any(start_jit):
            p0, R0 = self._fk_tcp(q0)
            q0 = self._ik(p0 + start_jit, R0, q0)
        # cameras: position and pan/tilt jitter about the nominal pose (no roll)
        cam_pose = {}
        for s in SIDES:
            pos0, quat0 = self._cam_base[s]
            R0 = np.zeros(9)
            mujoco.mju_quat2Mat(R0, quat0)
            R0 = R0.reshape(3, 3)
            pos = pos0 + u(amp.camera_pos_m, 3)
            pan, tilt = u(amp.camera_rot_rad, 2)
            R = _rot(np.array([0, 0, 1.0]), pan) @ _rot(R0[:, 0], tilt) @ R0
            cam_pose[s] = (pos, R)
        lights = []
        for L in scene.lights:
            dvec = np.array(L.direction, float)
            dvec = dvec / np.linalg.norm(dvec)
            if jit and amp.light_dir_rad > 0:
                axis = np.cross(dvec, _rand_unit(rng))
                dvec = _rot(axis / np.linalg.norm(axis), float(u(amp.light_dir_rad))) @ dvec
            else:
                _rand_unit(rng)
            inten = max(0.0, L.intensity * (1.0 + float(u(amp.light_intensity))))
            lights.append((dvec, inten))

        # peg-point offset guess: true offset + an error of the configured size
        err = self.task.controller.peg_offset_error_m
        self.true_peg_point_offset = np.array([0.0, 0.0, sc.PEG_TOP + self.peg.length])
        self.peg_point_offset_guess = self.true_peg_point_offset + err * _rand_unit(rng)
        for a in (self.true_peg_point_offset, self.peg_point_offset_guess):
            a.setflags(write=False)

        # apply to the model (static bodies, cameras, lights)
        _, R_tcp = self._fk_tcp(q0)
        peg_yaw = math.atan2(R_tcp[1, 0], R_tcp[0, 0])  # tool x axis, horizontal when down
        self.hole_yaw = peg_yaw + yaw_rel + yaw_jit
        m.body_pos[self._fixture_body] = [hole_xy[0], hole_xy[1], 0.0]
        m.body_quat[self._fixture_body] = [
            math.cos(self.hole_yaw / 2),
            0,
            0,
            math.sin(self.hole_yaw / 2),
        ]
        for s in SIDES:
            pos, R = cam_pose[s]
            m.cam_pos[self._cam[s]] = pos
            q = np.zeros(4)
            mujoco.mju_mat2Quat(q, R.ravel())
            m.cam_quat[self._cam[s]] = q
        for k, (dvec, inten) in enumerate(lights):
            lid = m.light(f"light_{k}").id
            m.light_dir[lid] = dvec
            m.light_pos[lid] = look - 1.5 * dvec
            m.light_diffuse[lid] = [inten] * 3
        self.trial_name = name

        # robot at q0, peg in the closed gripper, weld on
        mujoco.mj_resetData(m, d)
        d.qpos[self._qadr] = q0
        d.ctrl[self._act_fingers] = 0.0
        mujoco.mj_kinematics(m, d)
        Rg = d.xmat[self._gripper_body].reshape(3, 3)
        pg = d.xpos[self._gripper_body]
        peg_pos = pg + Rg @ np.array([0, 0, sc.PEG_TOP + self.peg.length / 2])
        qpeg = np.zeros(4)
        mujoco.mju_mat2Quat(qpeg, Rg.ravel())
        d.qpos[self._peg_free_q : self._peg_free_q + 3] = peg_pos
        d.qpos[self._peg_free_q + 3 : self._peg_free_q + 7] = qpeg
        self._set_weld_here()
        d.eq_active[self._weld] = 1
        self._grasped = True
        self._gripper_closed = True
        mujoco.mj_forward(m, d)
        self._tune_servos()
        self._q_ref = q0.copy()
        self._qd_ref = np.zeros(6)
        self._qd_cmd = np.zeros(6)
        d.ctrl[self._act_pos] = q0
        d.ctrl[self._act_vel] = 0.0
        self._t0 = d.time
        self._released_at: float | None = None
        self._insertion_t: float | None = None
        self._max_f_pre = 0.0
        self._max_f = 0.0
        self._stopped = False
        self._last_force = 0.0
        self.q0 = q0.copy()
        self.hole_xy = hole_xy.copy()

    def _tune_servos(self) -> None:
        """Critically damped joint servos: kv = 2 sqrt(kp * M_jj) at the start pose."""
        m, d = self.model, self.data
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        for k, (ap, av, va) in enumerate(
            zip(self._act_pos, self._act_vel, self._vadr, strict=True)
        ):
            kp = sc.KP[k]
            kv = 2.0 * math.sqrt(kp * M[va, va])
            m.actuator_gainprm[av, 0] = kv
            m.actuator_biasprm[av, 2] = -kv
            assert m.actuator_gainprm[ap, 0] == kp

    def _set_weld_here(self) -> None:
        """Weld the peg to the gripper at their current relative pose."""
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        p1, q1 = d.xpos[self._gripper_body], d.xquat[self._gripper_body]
        p2, q2 = d.xpos[self._peg_body], d.xquat[self._peg_body]
        # eq_data: anchor(3), relpos(3), relquat(4), torquescale: pose of body2 in body1
        q1inv = np.zeros(4)
        mujoco.mju_negQuat(q1inv, q1)
        relpos = np.zeros(3)
        mujoco.mju_rotVecQuat(relpos, p2 - p1, q1inv)
        relq = np.zeros(4)
        mujoco.mju_mulQuat(relq, q1inv, q2)
        m.eq_data[self._weld, 0:3] = 0.0
        m.eq_data[self._weld, 3:6] = relpos
        m.eq_data[self._weld, 6:10] = relq
        m.eq_data[self._weld, 10] = 1.0

    # ------------------------------------------------------------------ kinematics helpers
    def nominal_peg_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sim-side helper (tests, scripted motions): the nominal peg point (3,) and the tool
        rotation (3, 3) at configuration q, from MuJoCo's kinematics."""
        return self._fk_tcp(np.asarray(q, float))

    def ik(self, p: np.ndarray, R: np.ndarray, q_init: np.ndarray) -> np.ndarray:
        """Sim-side helper: joint values (6,) putting the nominal peg point at ``p`` with tool
        rotation ``R``, by damped least squares from ``q_init``."""
        return self._ik(np.asarray(p, float), np.asarray(R, float), q_init)

    def _fk_tcp(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = self._ik_data
        d.qpos[self._qadr] = q
        mujoco.mj_kinematics(self.model, d)
        return d.site_xpos[self._tcp_site].copy(), d.site_xmat[self._tcp_site].reshape(3, 3).copy()

    def _ik(self, p: np.ndarray, R: np.ndarray, q_init: np.ndarray) -> np.ndarray:
        """Damped least squares on the nominal peg point (MuJoCo kinematics)."""
        m, d = self.model, self._ik_data
        q = np.array(q_init, float)
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        for _ in range(200):
            d.qpos[self._qadr] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            pc = d.site_xpos[self._tcp_site]
            Rc = d.site_xmat[self._tcp_site].reshape(3, 3)
            e_p = p - pc
            Re = R @ Rc.T
            e_r = 0.5 * np.array([Re[2, 1] - Re[1, 2], Re[0, 2] - Re[2, 0], Re[1, 0] - Re[0, 1]])
            e = np.r_[e_p, e_r]
            if np.linalg.norm(e) < 1e-12:
                break
            mujoco.mj_jacSite(m, d, jp, jr, self._tcp_site)
            J = np.vstack([jp, jr])[:, self._vadr]
            q = q + J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(6), e)
        if np.linalg.norm(e) > 1e-6:
            raise RuntimeError(f"IK did not converge to {p} (error {np.linalg.norm(e):.2e})")
        return np.clip(q, self.q_min, self.q_max)

    # ------------------------------------------------------------------ Robot
    @property
    def dof(self) -> int:
        return 6

    @property
    def joint_names(self) -> tuple[str, ...]:
        return sc.JOINTS

    def joint_positions(self) -> np.ndarray:
        return self.data.qpos[self._qadr].copy()

    def joint_velocities(self) -> np.ndarray:
        return self.data.qvel[self._vadr].copy()

    def command_joint_velocity(self, qd: np.ndarray) -> None:
        qd = np.asarray(qd, dtype=np.float64)
        if qd.shape != (6,):
            raise ValueError(f"joint velocity command must have shape (6,), got {qd.shape}")
        if not np.all(np.isfinite(qd)):
            raise ValueError(f"joint velocity command is not finite: {qd}")
        if self._stopped:
            return  # protective stop: the arm ignores motion commands until reset()
        self._qd_cmd = np.clip(qd, -self.qd_max, self.qd_max)

    def set_gripper(self, closed: bool) -> None:
        """Close: fingers close and, if the peg sits between them, it is welded to the
        gripper. Open: the weld is switched off and the fingers open."""
        m, d = self.model, self.data
        if closed:
            d.ctrl[self._act_fingers] = 0.0
            if not self._grasped and self._peg_in_fingers():
                self._set_weld_here()
                d.eq_active[self._weld] = 1
                self._grasped = True
            self._gripper_closed = True
        else:
            d.eq_active[self._weld] = 0
            d.ctrl[self._act_fingers] = sc.FINGER_OPEN
            if self._grasped:
                self._released_at = d.time
            self._grasped = False
            self._gripper_closed = False
        mujoco.mj_forward(m, d)

    def grasp(self) -> None:
        self.set_gripper(True)

    def release(self) -> None:
        self.set_gripper(False)

    @property
    def grasped(self) -> bool:
        return self._grasped

    @property
    def protective_stop(self) -> bool:
        """True once the peg-fixture force exceeded ``scene.protective_stop_N``; the arm then
        holds still and ignores velocity commands until ``reset()``."""
        return self._stopped

    def _peg_in_fingers(self) -> bool:
        d = self.data
        Rg = d.xmat[self._gripper_body].reshape(3, 3)
        rel = Rg.T @ (d.xpos[self._peg_body] - d.xpos[self._gripper_body])
        Rp = d.xmat[self._peg_body].reshape(3, 3)
        target_z = sc.PEG_TOP + self.peg.length / 2
        aligned = float(Rg[:, 2] @ Rp[:, 2]) > math.cos(0.1)
        return bool(np.hypot(rel[0], rel[1]) < 0.004 and abs(rel[2] - target_z) < 0.01 and aligned)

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
        m, d = self.model, self.data
        dt = m.opt.timestep
        amax = self.task.scene.accel_limit_rad_s2 * dt
        for _ in range(n):
            # velocity reference over [t, t + dt], under the acceleration limit; stop at a
            # joint limit (the reference would leave the range within this step)
            self._qd_ref += np.clip(self._qd_cmd - self._qd_ref, -amax, amax)
            q_next = self._q_ref + self._qd_ref * dt
            clipped = (q_next < self.q_min) | (q_next > self.q_max)
            if np.any(clipped):
                q_next = np.clip(q_next, self.q_min, self.q_max)
                self._qd_ref[clipped] = 0.0
            d.ctrl[self._act_pos] = self._q_ref  # the reference at t, for the state at t
            d.ctrl[self._act_vel] = self._qd_ref
            mujoco.mj_step(m, d)
            self._q_ref = q_next
            self._monitor()
        # mj_step leaves positions of bodies/sites/cameras at the step's start; bring them to
        # the new qpos so images, truth() and joint_positions() describe the same instant
        mujoco.mj_kinematics(m, d)

    def _monitor(self) -> None:
        m, d = self.model, self.data
        f = 0.0
        if d.ncon:
            g = d.contact.geom[: d.ncon]
            sel = (self._is_peg[g[:, 0]] & self._is_fix[g[:, 1]]) | (
                self._is_peg[g[:, 1]] & self._is_fix[g[:, 0]]
            )
            if np.any(sel):
                out = np.zeros(6)
                for i in np.flatnonzero(sel):
                    mujoco.mj_contactForce(m, d, int(i), out)
                    f += abs(out[0])
        self._last_force = f
        if self._insertion_t is None:
            depth, lateral, _ = self._peg_state()
            inside = lateral <= self.clearance_m + 1e-3
            if inside and depth >= self.task.scene.success.insertion_start_depth_m:
                self._insertion_t = self.now()
            else:
                self._max_f_pre = max(self._max_f_pre, f)
        self._max_f = max(self._max_f, f)
        limit = self.task.scene.protective_stop_N
        if limit > 0 and f > limit and not self._stopped:
            # like the UR's force safety limit: stop where it is and hold
            self._stopped = True
            self._qd_cmd = np.zeros(6)
            self._qd_ref = np.zeros(6)
            self._q_ref = self.data.qpos[self._qadr].copy()

    def mark_insertion_started(self) -> None:
        """The runner calls this when its insertion phase begins; peg-fixture contact after
        this (or after the peg point passes the rim) no longer counts as a collision."""
        if self._insertion_t is None:
            self._insertion_t = self.now()

    # ------------------------------------------------------------------ cameras
    @property
    def image_size(self) -> tuple[int, int]:
        return self._size

    def _renderer(self, key: str, w: int, h: int) -> mujoco.Renderer:
        r = self._renderers.get(key)
        if r is None:
            vis = self.model.vis.global_
            size = vis.offwidth, vis.offheight
            # a renderer's framebuffer is sized from the model when it is made
            vis.offwidth, vis.offheight = max(w, size[0]), max(h, size[1])
            try:
                r = mujoco.Renderer(self.model, height=h, width=w)
            finally:
                vis.offwidth, vis.offheight = size
            fl = r.scene.flags
            fl[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(self.task.scene.shadows)
            fl[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
            fl[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
            if key.startswith("seg"):
                r.enable_segmentation_rendering()
            self._renderers[key] = r
        return r

    def render(self, side: str) -> np.ndarray:
        """One camera's image, (H, W, 3) uint8 RGB."""
        cam = self._side(side)
        r = self._renderer("rgb", *self._size)
        r.update_scene(self.data, camera=cam, scene_option=self._vopt)
        return r.render()

    def capture(self) -> tuple[np.ndarray, np.ndarray]:
        return self.render("left"), self.render("right")

    def render_overview(self, size: tuple[int, int] = (800, 600)) -> np.ndarray:
        r = self._renderer(f"overview{size}", *size)
        r.update_scene(self.data, camera="overview", scene_option=self._vopt)
        return r.render()

    def segmentation(self, side: str, *, supersample: int = 1) -> dict[str, np.ndarray]:
        """Per-object masks (H, W) bool from MuJoCo's segmentation rendering: ``peg``, ``hole``
        (the fixture's red parts), ``fixture`` (all of it, including the dark lining).

        supersample k renders (k H, k W) masks of the same view: pixel (i, j) there covers
        ((i + 0.5) / k - 0.5, (j + 0.5) / k - 0.5) in image pixels (for sub-pixel truth)."""
        cam = self._side(side)
        if not isinstance(supersample, int) or not 1 <= supersample <= 8:
            raise ValueError(f"supersample must be an integer in 1..8, got {supersample!r}")
        w, h = self._size
        r = self._renderer(f"seg{supersample}", supersample * w, supersample * h)
        r.update_scene(self.data, camera=cam, scene_option=self._vopt)
        seg = r.render()
        ids, types = seg[..., 0], seg[..., 1]
        geom = types == int(mujoco.mjtObj.mjOBJ_GEOM)
        return {
            "peg": geom & np.isin(ids, list(self._peg_geoms)),
            "hole": geom & np.isin(ids, list(self._red_geoms)),
            "fixture": geom & np.isin(ids, list(self._fixture_geoms)),
            "marker": geom & (ids == self._marker_geom),
        }

    def set_marker(self, pos: np.ndarray | None) -> None:
        """Show a 5 mm blue sphere at ``pos`` (3,) [m] in the base frame, or hide it (None)."""
        p = np.array([0.0, 0.0, -10.0]) if pos is None else np.asarray(pos, float)
        self.data.mocap_pos[self.model.body_mocapid[self._marker_body]] = p
        mujoco.mj_kinematics(self.model, self.data)

    def _side(self, side: str) -> int:
        if side not in self._cam:
            raise ValueError(f"camera side must be 'left' or 'right', got {side!r}")
        return self._cam[side]

    def true_projection(self, side: str) -> np.ndarray:
        """The true 3x4 pixel projection M of a camera: [u, v, 1] ~ M @ [p; 1], p in the base
        frame [m], (u, v) in pixels with pixel (row v, column u) centred on integers."""
        cid = self._side(side)
        m, d = self.model, self.data
        w, h = self._size
        f = 0.5 * h / math.tan(math.radians(m.cam_fovy[cid]) / 2)
        K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
        mujoco.mj_kinematics(m, d)  # camera poses follow model edits immediately
        Rwc = d.cam_xmat[cid].reshape(3, 3)  # columns: cam x (right), y (up), z (back)
        Rcw = np.diag([1.0, -1.0, -1.0]) @ Rwc.T  # to x right, y down, z forward
        t = -Rcw @ d.cam_xpos[cid]
        return K @ np.hstack([Rcw, t[:, None]])

    def initial_camera_guess(self, *, seed: int, guess: CameraGuess) -> dict[str, np.ndarray]:
        """The adaptive law's start: each true camera perturbed in seeded random directions
        by ``guess`` (focal error, rotation, translation), the paper's uncalibrated start."""
        w, h = self._size
        out = {}
        for k, side in enumerate(SIDES):
            cam = camera_from_matrix(self.true_projection(side), w, h)
            rough = perturbed(
                cam,
                seed=seed * 2 + k,
                focal_error=guess.focal_error,
                rotation_deg=guess.rotation_deg,
                translation_m=guess.translation_m,
            )
            out[side] = rough.M
        return out

    def project(self, side: str, p: np.ndarray) -> np.ndarray:
        """Pixel (u, v) of a base-frame point through the true camera, shape (2,)."""
        y = self.true_projection(side) @ np.r_[p, 1.0]
        return y[:2] / y[2]

    # ------------------------------------------------------------------ ground truth
    def _peg_state(self) -> tuple[float, float, float]:
        d = self.data
        hole = d.site_xpos[self._hole_site]
        Rh = d.xmat[self._fixture_body].reshape(3, 3)
        rel = Rh.T @ (d.site_xpos[self._peg_site] - hole)
        z_peg = d.xmat[self._peg_body].reshape(3, 3)[:, 2]  # top -> bottom
        tilt = math.acos(float(np.clip(-z_peg @ Rh[:, 2], -1.0, 1.0)))
        return float(-rel[2]), float(np.hypot(rel[0], rel[1])), tilt

    def truth(self) -> Truth:
        d = self.data
        peg = d.site_xpos[self._peg_site].copy()
        hole = d.site_xpos[self._hole_site].copy()
        depth, lateral, tilt = self._peg_state()
        return Truth(
            time_s=self.now(),
            peg_point=peg,
            hole_point=hole,
            peg_px={s: self.project(s, peg) for s in SIDES},
            hole_px={s: self.project(s, hole) for s in SIDES},
            contact_force_N=float(self._last_force),
            insertion_depth_m=depth,
            lateral_offset_m=lateral,
            peg_tilt_rad=tilt,
            grasped=self._grasped,
            insertion_started=self._insertion_t is not None,
            max_force_before_insertion_N=float(self._max_f_pre),
            protective_stop=self._stopped,
        )

    def place_peg(self, pos: np.ndarray, *, tilt_rad: float = 0.0) -> None:
        """Test helper: put the (released) peg with its bottom-face centre at ``pos``, its
        axis vertical (or tilted about x), at rest."""
        m, d = self.model, self.data
        d.eq_active[self._weld] = 0
        self._grasped = False
        self._gripper_closed = False
        d.ctrl[self._act_fingers] = sc.FINGER_OPEN
        R = _rot(np.array([1.0, 0, 0]), math.pi + tilt_rad)  # peg z (top->bottom) down
        R = _rot(np.array([0, 0, 1.0]), self.hole_yaw) @ R
        centre = np.asarray(pos, float) - R[:, 2] * self.peg.length / 2
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, R.ravel())
        d.qpos[self._peg_free_q : self._peg_free_q + 3] = centre
        d.qpos[self._peg_free_q + 3 : self._peg_free_q + 7] = q
        d.qvel[self._peg_free_v : self._peg_free_v + 6] = 0.0
        self._released_at = d.time
        mujoco.mj_forward(m, d)

    def success(self, *, settle: bool = True) -> SuccessReport:
        """Score the episode. With ``settle``, physics runs (robot commanded still) until
        ``scene.success.settle_s`` has passed since the release."""
        cfg = self.task.scene.success
        d = self.data
        if settle and self._released_at is not None:
            self._qd_cmd = np.zeros(6)
            remaining = cfg.settle_s - (d.time - self._released_at)
            if remaining > 0:
                self.step_physics(int(math.ceil(remaining / self.physics_dt)))
        depth, lateral, tilt = self._peg_state()
        speed = float(np.linalg.norm(d.qvel[self._peg_free_v : self._peg_free_v + 3]))
        released = not self._grasped
        at_rest = speed < 0.01
        collided = bool(self._max_f_pre > cfg.contact_force_N)
        reasons = []
        if not released:
            reasons.append("peg not released")
        if lateral > self.clearance_m + 1e-3:
            reasons.append(
                f"peg not in the hole (axis {lateral * 1e3:.1f} mm from the hole's axis)"
            )
        elif depth < cfg.depth_m:
            reasons.append(f"depth {depth * 1e3:.1f} mm < {cfg.depth_m * 1e3:.1f} mm")
        if tilt > cfg.tilt_max_rad:
            reasons.append(f"tilt {math.degrees(tilt):.1f} deg > bound")
        if collided:
            reasons.append(
                f"peg-fixture contact {self._max_f_pre:.2f} N before insertion began "
                f"(> {cfg.contact_force_N} N)"
            )
        if self._stopped:
            reasons.append(
                f"protective stop (peg-fixture force > {self.task.scene.protective_stop_N} N)"
            )
        if not at_rest:
            reasons.append(f"peg still moving ({speed:.3f} m/s)")
        t_ins = None if self._insertion_t is None else float(self._insertion_t)
        return SuccessReport(
            success=not reasons,
            depth_m=depth,
            tilt_rad=tilt,
            lateral_offset_m=lateral,
            released=released,
            at_rest=at_rest,
            collision_before_insertion=collided,
            max_force_before_insertion_N=float(self._max_f_pre),
            max_force_N=float(self._max_f),
            insertion_started_s=t_ins,
            reasons=tuple(reasons),
            protective_stop=self._stopped,
        )

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def sc_down_rotation(yaw: float = 0.0) -> np.ndarray:
    """Tool rotation with z pointing down and x along world -x rotated by ``yaw``."""
    R = np.array([[-1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]])
    return _rot(np.array([0, 0, 1.0]), yaw) @ R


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
