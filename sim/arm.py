"""The simulated UR3e: ``speedj``-like joint servos, the gripper's weld, and MuJoCo FK/IK.

Control is UR ``speedj``-like: the commanded joint velocity is approached under an
acceleration limit of the leading axis (the change is scaled, its direction kept),
integrated into a position reference, and tracked by stiff joint servos (position +
velocity feedback, gravity compensated), so the flange follows the reference kinematics
closely. A protective stop (set by the contact monitor) holds the arm still.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Callable

import mujoco
import numpy as np

from sim import scene as sc
from sim.ids import SceneIds


def urdf_speed_limits(urdf_path: str) -> np.ndarray:
    """The joints' ``<limit velocity>`` from the URDF (the numbers Pinocchio reads) (6,)."""
    root = ET.parse(urdf_path).getroot()
    lim: dict[str, float] = {}
    for j in root.iter("joint"):
        el = j.find("limit")
        if el is not None:
            lim[str(j.get("name"))] = float(el.get("velocity", "nan"))
    return np.array([lim[j] for j in sc.JOINTS])


class Arm:
    """Joint servos, gripper and kinematics helpers of the simulated arm."""

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        ids: SceneIds,
        *,
        qd_max: np.ndarray,
        accel_limit_rad_s2: float,
        peg_length_m: float,
    ) -> None:
        self.model, self.data, self.ids = model, data, ids
        self._ik_data = mujoco.MjData(model)
        j = [model.joint(n).id for n in sc.JOINTS]
        self.q_min = model.jnt_range[j, 0].copy()
        self.q_max = model.jnt_range[j, 1].copy()
        self.qd_max = qd_max
        self.accel_limit = accel_limit_rad_s2
        self.peg_length = peg_length_m
        self.stopped = False
        self.grasped = False
        self.released_at: float | None = None
        self.q_ref = np.zeros(6)
        self.qd_ref = np.zeros(6)
        self.qd_cmd = np.zeros(6)
        self.stop_decel: float | None = None  # [rad/s^2] while a commanded stop is active

    # ------------------------------------------------------------------ start
    def start(self, q0: np.ndarray) -> None:
        """Robot at ``q0`` at rest, the peg welded in the closed gripper."""
        m, d, ids = self.model, self.data, self.ids
        mujoco.mj_resetData(m, d)
        d.qpos[ids.qadr] = q0
        d.ctrl[ids.act_fingers] = 0.0
        mujoco.mj_kinematics(m, d)
        Rg = d.xmat[ids.gripper_body].reshape(3, 3)
        pg = d.xpos[ids.gripper_body]
        peg_pos = pg + Rg @ np.array([0, 0, sc.PEG_TOP + self.peg_length / 2])
        qpeg = np.zeros(4)
        mujoco.mju_mat2Quat(qpeg, Rg.ravel())
        d.qpos[ids.peg_free_q : ids.peg_free_q + 3] = peg_pos
        d.qpos[ids.peg_free_q + 3 : ids.peg_free_q + 7] = qpeg
        self._set_weld_here()
        d.eq_active[ids.weld] = 1
        self.grasped = True
        mujoco.mj_forward(m, d)
        self._tune_servos()
        self.q_ref = q0.copy()
        self.qd_ref = np.zeros(6)
        self.qd_cmd = np.zeros(6)
        d.ctrl[ids.act_pos] = q0
        d.ctrl[ids.act_vel] = 0.0
        self.released_at = None
        self.stopped = False
        self.stop_decel = None

    def _tune_servos(self) -> None:
        """Critically damped joint servos: kv = 2 sqrt(kp * M_jj) at the start pose."""
        m, d, ids = self.model, self.data, self.ids
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        for k, (ap, av, va) in enumerate(zip(ids.act_pos, ids.act_vel, ids.vadr, strict=True)):
            kp = sc.KP[k]
            kv = 2.0 * math.sqrt(kp * M[va, va])
            m.actuator_gainprm[av, 0] = kv
            m.actuator_biasprm[av, 2] = -kv
            assert m.actuator_gainprm[ap, 0] == kp

    def _set_weld_here(self) -> None:
        """Weld the peg to the gripper at their current relative pose."""
        m, d, ids = self.model, self.data, self.ids
        mujoco.mj_kinematics(m, d)
        p1, q1 = d.xpos[ids.gripper_body], d.xquat[ids.gripper_body]
        p2, q2 = d.xpos[ids.peg_body], d.xquat[ids.peg_body]
        # eq_data: anchor(3), relpos(3), relquat(4), torquescale: pose of body2 in body1
        q1inv = np.zeros(4)
        mujoco.mju_negQuat(q1inv, q1)
        relpos = np.zeros(3)
        mujoco.mju_rotVecQuat(relpos, p2 - p1, q1inv)
        relq = np.zeros(4)
        mujoco.mju_mulQuat(relq, q1inv, q2)
        m.eq_data[ids.weld, 0:3] = 0.0
        m.eq_data[ids.weld, 3:6] = relpos
        m.eq_data[ids.weld, 6:10] = relq
        m.eq_data[ids.weld, 10] = 1.0

    # ------------------------------------------------------------------ joints
    def joint_positions(self) -> np.ndarray:
        return self.data.qpos[self.ids.qadr].copy()

    def joint_velocities(self) -> np.ndarray:
        return self.data.qvel[self.ids.vadr].copy()

    def command(self, qd: np.ndarray) -> None:
        qd = np.asarray(qd, dtype=np.float64)
        if qd.shape != (6,):
            raise ValueError(f"joint velocity command must have shape (6,), got {qd.shape}")
        if not np.all(np.isfinite(qd)):
            raise ValueError(f"joint velocity command is not finite: {qd}")
        if self.stopped:
            return  # protective stop: the arm ignores motion commands until reset()
        self.qd_cmd = np.clip(qd, -self.qd_max, self.qd_max)
        self.stop_decel = None  # a motion command ends a commanded stop

    def stop(self, deceleration_rad_s2: float) -> None:
        """Commanded stop (UR ``speedStop``/``stopj``): the velocity reference ramps to zero,
        each joint decelerating at ``deceleration_rad_s2`` [rad/s^2], until a new command."""
        a = float(deceleration_rad_s2)
        if not (math.isfinite(a) and a > 0):
            raise ValueError(f"stop deceleration must be positive and finite, got {a}")
        self.qd_cmd = np.zeros(6)
        self.stop_decel = a

    def protective_stop(self) -> None:
        """Stop where the arm is and hold (like the UR's force safety limit)."""
        self.stopped = True
        self.qd_cmd = np.zeros(6)
        self.qd_ref = np.zeros(6)
        self.q_ref = self.data.qpos[self.ids.qadr].copy()

    def step(self, n: int, after_step: Callable[[], None]) -> None:
        """``n`` physics steps tracking the velocity reference; ``after_step`` after each."""
        m, d, ids = self.model, self.data, self.ids
        dt = m.opt.timestep
        for _ in range(n):
            amax = (self.accel_limit if self.stop_decel is None else self.stop_decel) * dt
            # velocity reference over [t, t + dt], under the acceleration limit; stop at a
            # joint limit (the reference would leave the range within this step)
            # leading-axis limit (UR speedj/stopj: "acceleration of leading axis"): the
            # whole change is scaled, so the velocity keeps its direction while it ramps
            dv = self.qd_cmd - self.qd_ref
            lead = float(np.max(np.abs(dv)))
            self.qd_ref += dv if lead <= amax else dv * (amax / lead)
            q_next = self.q_ref + self.qd_ref * dt
            clipped = (q_next < self.q_min) | (q_next > self.q_max)
            if np.any(clipped):
                q_next = np.clip(q_next, self.q_min, self.q_max)
                self.qd_ref[clipped] = 0.0
            d.ctrl[ids.act_pos] = self.q_ref  # the reference at t, for the state at t
            d.ctrl[ids.act_vel] = self.qd_ref
            mujoco.mj_step(m, d)
            self.q_ref = q_next
            after_step()
        # mj_step leaves positions of bodies/sites/cameras at the step's start; bring them to
        # the new qpos so images, truth() and joint_positions() describe the same instant
        mujoco.mj_kinematics(m, d)

    # ------------------------------------------------------------------ gripper
    def set_gripper(self, closed: bool) -> None:
        """Close: fingers close and, if the peg sits between them, it is welded to the
        gripper. Open: the weld is switched off and the fingers open."""
        m, d, ids = self.model, self.data, self.ids
        if closed:
            d.ctrl[ids.act_fingers] = 0.0
            if not self.grasped and self._peg_in_fingers():
                self._set_weld_here()
                d.eq_active[ids.weld] = 1
                self.grasped = True
        else:
            d.eq_active[ids.weld] = 0
            d.ctrl[ids.act_fingers] = sc.FINGER_OPEN
            if self.grasped:
                self.released_at = d.time
            self.grasped = False
        mujoco.mj_forward(m, d)

    def _peg_in_fingers(self) -> bool:
        d, ids = self.data, self.ids
        Rg = d.xmat[ids.gripper_body].reshape(3, 3)
        rel = Rg.T @ (d.xpos[ids.peg_body] - d.xpos[ids.gripper_body])
        Rp = d.xmat[ids.peg_body].reshape(3, 3)
        target_z = sc.PEG_TOP + self.peg_length / 2
        aligned = float(Rg[:, 2] @ Rp[:, 2]) > math.cos(0.1)
        return bool(np.hypot(rel[0], rel[1]) < 0.004 and abs(rel[2] - target_z) < 0.01 and aligned)

    # ------------------------------------------------------------------ kinematics
    def fk_tcp(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The nominal peg point (3,) [m] and the tool rotation (3, 3) at ``q`` (MuJoCo)."""
        d = self._ik_data
        d.qpos[self.ids.qadr] = np.asarray(q, float)
        mujoco.mj_kinematics(self.model, d)
        site = self.ids.tcp_site
        return d.site_xpos[site].copy(), d.site_xmat[site].reshape(3, 3).copy()

    def ik(self, p: np.ndarray, R: np.ndarray, q_init: np.ndarray) -> np.ndarray:
        """Joint values (6,) putting the nominal peg point at ``p`` with tool rotation ``R``,
        by damped least squares from ``q_init`` (MuJoCo kinematics)."""
        m, d, site = self.model, self._ik_data, self.ids.tcp_site
        p, R = np.asarray(p, float), np.asarray(R, float)
        q = np.array(q_init, float)
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        for _ in range(200):
            d.qpos[self.ids.qadr] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            Re = R @ d.site_xmat[site].reshape(3, 3).T
            e_r = 0.5 * np.array([Re[2, 1] - Re[1, 2], Re[0, 2] - Re[2, 0], Re[1, 0] - Re[0, 1]])
            e = np.r_[p - d.site_xpos[site], e_r]
            if np.linalg.norm(e) < 1e-12:
                break
            mujoco.mj_jacSite(m, d, jp, jr, site)
            J = np.vstack([jp, jr])[:, self.ids.vadr]
            q = q + J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(6), e)
        if np.linalg.norm(e) > 1e-6:
            raise RuntimeError(f"IK did not converge to {p} (error {np.linalg.norm(e):.2e})")
        return np.clip(q, self.q_min, self.q_max)
