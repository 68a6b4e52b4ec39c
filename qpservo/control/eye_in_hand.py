"""Eye-in-hand image-moment servo: region moments -> camera twist -> joint velocity (QP).

Example::

    cam = ArmCamera(RobotModel.from_urdf(urdf), T_fc)      # T_fc: flange -> camera
    servo = EyeInHandServo(cam, K, (640, 480), EyeInHandSettings())
    goal = MomentGoal.from_moments(m_star, z_star=0.15)
    qd, rec = servo.tick(q, RegionObservation.from_contours(contours, plane=plane), goal, dt)

Per tick: the moment feature (x_n, y_n, a_n[, alpha]) and, in the 6-DOF mode, the target
plane's tilt (t_x, t_y) from the depth image, give ``e`` and ``L``; the nominal camera
twist ``v = -gain L_c^+ e`` over the controlled twist components (scaled down as a whole
to the speed bounds, so its direction is kept); the QP then finds ``qd`` with
``J_cam qd`` closest to ``v`` under joint position/speed limits, the Cartesian speed
bound, the region-in-image rows and equality rows holding the uncontrolled components.

alpha is controlled only when both the desired and the current region have an
orientation (``MomentFeature.alpha_controlled``). Otherwise ``w_z`` is *held* (an
equality row ``w_z = 0``) and the record says so; it is never servoed on noise.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from qpservo.features import MomentFeature, Moments, PlaneFeature, alpha_observable, plane_tilt
from qpservo.qp import (
    InfeasibleTick,
    Provider,
    QPProblem,
    build,
    make_solver,
    solve,
    velocity_tracking,
)
from qpservo.qp.camera_axis_hold import TWIST_NAMES, CameraAxisHold
from qpservo.qp.camera_context import CameraTickContext
from qpservo.qp.joint_acceleration_limit import JointAccelerationLimit
from qpservo.qp.region_in_image import RegionInImage
from qpservo.qp.robot_limits import robot_limits
from qpservo.settings.eye_in_hand import EyeInHandSettings


class CameraModel(Protocol):
    """What the servo needs of the thing carrying the camera."""

    @property
    def dof(self) -> int: ...
    @property
    def q_min(self) -> np.ndarray: ...
    @property
    def q_max(self) -> np.ndarray: ...
    @property
    def qd_max(self) -> np.ndarray: ...

    def camera_jacobian(self, q: np.ndarray) -> np.ndarray:
        """(6, dof): camera twist (v, w) in the camera frame = J qd."""
        ...

    def camera_rotation(self, q: np.ndarray) -> np.ndarray:
        """(3, 3) camera orientation in the world (base) frame."""
        ...


class FreeCamera:
    """A free-flying camera driven by its twist (``qd`` = camera-frame twist, ``J = I``):
    the kinematic simulation's carrier. No joint limits; the speed polytope is taken in
    camera axes (``camera_rotation = I``), which bounds the same speeds."""

    dof = 6

    def __init__(self, *, max_twist: float = 10.0) -> None:
        self.q_min = np.full(6, -1e6)
        self.q_max = np.full(6, 1e6)
        self.qd_max = np.full(6, max_twist)

    def camera_jacobian(self, q: np.ndarray) -> np.ndarray:
        return np.eye(6)

    def camera_rotation(self, q: np.ndarray) -> np.ndarray:
        return np.eye(3)


class ArmCamera:
    """A camera fixed on an arm's flange: ``model`` is a ``RobotModel`` whose tip frame is
    the flange (tool0); ``T_fc`` (4, 4) the hand-eye transform (camera pose in the flange
    frame, OpenCV camera axes), e.g. from the URDF's camera frame."""

    def __init__(self, model, T_fc: np.ndarray) -> None:
        T_fc = np.asarray(T_fc, float)
        if T_fc.shape != (4, 4) or not np.allclose(T_fc[:3, :3].T @ T_fc[:3, :3], np.eye(3)):
            raise ValueError("T_fc must be a (4, 4) rigid transform (flange -> camera)")
        self.model = model
        self.T_fc = T_fc
        self.dof = model.dof
        self.q_min, self.q_max, self.qd_max = model.q_min, model.q_max, model.qd_max

    @classmethod
    def from_urdf(cls, path, *, camera_frame: str = "wrist_camera_optical") -> ArmCamera:
        """The flange model of the URDF and the hand-eye transform its fixed camera frame
        gives (tool0 -> ``camera_frame``), as calibrated."""
        from qpservo.model.kinematics import RobotModel

        flange = RobotModel.from_urdf(path)
        cam = RobotModel.from_urdf(path, tip_frame=camera_frame)
        q = np.zeros(flange.dof)
        T_fc = np.linalg.inv(flange.flange_pose(q)) @ cam.flange_pose(q)
        return cls(flange, T_fc)

    def camera_pose(self, q: np.ndarray) -> np.ndarray:
        """(4, 4) camera pose in the base frame."""
        return self.model.flange_pose(q) @ self.T_fc

    def camera_rotation(self, q: np.ndarray) -> np.ndarray:
        return self.camera_pose(q)[:3, :3]

    def camera_jacobian(self, q: np.ndarray) -> np.ndarray:
        """The flange Jacobian (base axes) moved to the camera origin and rotated into the
        camera frame: ``v_c = R_wc^T (v_f + w x r)``, ``w_c = R_wc^T w``, with
        ``r = R_wf p_fc`` the flange-to-camera lever arm."""
        T_wf = self.model.flange_pose(q)
        J = self.model.frame_jacobian(q)  # (6, n) LOCAL_WORLD_ALIGNED at the flange origin
        R_wc = T_wf[:3, :3] @ self.T_fc[:3, :3]
        r = T_wf[:3, :3] @ self.T_fc[:3, 3]
        Jv = J[:3] - np.cross(r, J[3:].T).T  # v_f + w x r  (w x r = -r x w)
        return np.vstack([R_wc.T @ Jv, R_wc.T @ J[3:]])


@dataclass(frozen=True)
class MomentGoal:
    """The desired region: its moments (normalised coordinates) seen at depth ``z_star``."""

    moments: Moments
    z_star: float  # [m]
    alpha_tol: float = 1e-2
    #: the target plane seen at the desired pose (from its depth image); None: parallel
    plane: tuple[float, float, float] | None = None
    name: str = ""

    def tilt_star(self) -> np.ndarray:
        """Desired plane tilt (t_x, t_y): the taught plane's, or 0 (parallel)."""
        return np.zeros(2) if self.plane is None else plane_tilt(self.plane)

    @property
    def alpha_observable(self) -> bool:
        """Whether the desired region has an orientation (decided once, from the goal)."""
        return alpha_observable(self.moments, tol=self.alpha_tol)


@dataclass(frozen=True)
class RegionObservation:
    """One frame's measurement: the region's moments and the points kept in view
    (normalised coordinates), the target plane from the depth image when available."""

    moments: Moments
    points: np.ndarray  # (k, 2) normalised, e.g. extreme points of the region
    plane: tuple[float, float, float] | None = None  # 1/Z = A x + B y + C [1/m]

    @classmethod
    def from_contours(cls, contours, *, plane=None) -> RegionObservation:
        """From the region's contours in normalised coordinates (list of (n, 2))."""
        m = Moments.from_polygon(contours)
        return cls(m, extreme_points(np.vstack(contours)), plane)


def extreme_points(xy: np.ndarray) -> np.ndarray:
    """(4, 2): leftmost, rightmost, top and bottom points of a point set (n, 2)."""
    xy = np.asarray(xy, float)
    return xy[[np.argmin(xy[:, 0]), np.argmax(xy[:, 0]), np.argmin(xy[:, 1]), np.argmax(xy[:, 1])]]


@dataclass(frozen=True)
class EyeInHandTickRecord:
    status: str  # optimal | infeasible | failed
    solver_status: str
    solve_time_s: float
    build_time_s: float
    tick_time_s: float
    active: tuple[str, ...]
    violated: tuple[str, ...]
    max_violation: float
    errors: dict[str, float]  # per feature name, current - desired
    alpha_controlled: bool
    alpha_decision: str  # why alpha is (not) controlled
    held: tuple[str, ...]  # twist components held at zero
    v_nom: np.ndarray  # (6,) nominal camera twist
    v_cmd: np.ndarray  # (6,) camera twist of the command, J_cam qd
    qd: np.ndarray
    qd_nom: np.ndarray


class EyeInHandServo:
    """IBVS on image moments through the per-tick QP (see the module docstring).

    ``camera``: a :class:`CameraModel` (``ArmCamera`` on the UR3e, ``FreeCamera`` in the
    kinematic simulation); ``K`` (3, 3) intrinsics [px]; ``image_size`` (W, H) [px]."""

    def __init__(
        self,
        camera: CameraModel,
        K: np.ndarray,
        image_size: tuple[int, int],
        settings: EyeInHandSettings | None = None,
    ) -> None:
        self.camera = camera
        self.K = np.asarray(K, float)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.settings = s = settings or EyeInHandSettings()
        self.solver = make_solver(s.solver)
        self._static: list[Provider] = [
            *robot_limits(camera, s),
            RegionInImage(margin_px=s.fov_margin_px, gamma=s.fov_gamma),
        ]
        self._accel = (
            None
            if s.joint_acceleration_rad_s2 is None
            else JointAccelerationLimit(s.joint_acceleration_rad_s2, camera.qd_max)
        )
        self.last_problem: QPProblem | None = None

    def features(self, obs: RegionObservation, goal: MomentGoal) -> list:
        """The feature kinds of this tick (moments, and the plane tilt in 6-DOF mode)."""
        s = self.settings
        mf = MomentFeature.from_moments(
            obs.moments, goal.moments, goal.z_star, plane=obs.plane, interaction_at=s.interaction_at
        )
        if not goal.alpha_observable and mf.alpha_controlled:  # goal's own tolerance rules
            mf = MomentFeature(mf.current, mf.desired, mf.L, False)
        out: list = [mf]
        if s.dof == "6dof" and obs.plane is not None:
            out.append(PlaneFeature.from_plane(obs.plane, goal.tilt_star()))
        return out

    def nominal_twist(self, feats: list) -> tuple[np.ndarray, tuple[str, ...], dict[str, float]]:
        """(6,) twist, the held components, the errors by name."""
        s = self.settings
        e = np.concatenate([f.error() for f in feats])
        L = np.vstack([f.interaction() for f in feats])
        names = [n for f in feats for n in f.names]
        held = set()
        if not feats[0].alpha_controlled:
            held.add("w_z")
        if s.dof == "4dof" or len(feats) == 1:
            held |= {"w_x", "w_y"}
        cols = [k for k, n in enumerate(TWIST_NAMES) if n not in held]
        v = np.zeros(6)
        v[cols] = -s.gain * np.linalg.lstsq(L[:, cols], e, rcond=None)[0]
        scale = max(
            float(np.linalg.norm(v[:3])) / (0.9 * s.max_speed_m_s),
            float(np.linalg.norm(v[3:])) / s.max_angular_speed_rad_s,
            1.0,
        )
        return (
            v / scale,
            tuple(n for n in TWIST_NAMES if n in held),
            dict(zip(names, e, strict=True)),
        )

    def tick(
        self,
        q: np.ndarray,
        obs: RegionObservation,
        goal: MomentGoal,
        dt: float,
        *,
        qd_now: np.ndarray | None = None,
    ) -> tuple[np.ndarray, EyeInHandTickRecord]:
        """One control tick: ``q`` (dof,) [rad]; ``qd_now`` (dof,) [rad/s] the velocity
        the robot holds when the command arrives (the last command; zero after a stop):
        with ``settings.joint_acceleration_rad_s2`` the command stays within one tick's
        reach of it (dropped for the tick when that conflicts with the hard rows).
        Returns ``qd`` (dof,) and the record."""
        t0 = time.perf_counter()
        s = self.settings
        if dt <= 0:
            raise ValueError(f"dt must be positive, got {dt}")
        q = np.asarray(q, float)
        feats = self.features(obs, goal)
        v_nom, held, errors = self.nominal_twist(feats)
        J = self.camera.camera_jacobian(q)
        R = self.camera.camera_rotation(q)
        n = J.shape[1]
        qd_nom = np.linalg.solve(J.T @ J + 1e-9 * np.eye(n), J.T @ v_nom)
        W = J.T @ np.diag([1.0, 1.0, 1.0, 0.02, 0.02, 0.02]) @ J + s.joint_weight * np.eye(n)
        objective = velocity_tracking(qd_nom, weight=W)
        t1 = time.perf_counter()
        ctx = self._context(q, J, R, dt, obs, goal, qd_now)
        providers = [*self._static, CameraAxisHold(held)]
        if self._accel is not None and ctx.qd_now is not None:
            providers.append(self._accel)
        t2 = time.perf_counter()
        res = self._solve(objective, providers, ctx)
        t3 = time.perf_counter()
        mf = feats[0]
        rec = EyeInHandTickRecord(
            status=res.status,
            solver_status=res.solver_status,
            solve_time_s=t3 - t2,
            build_time_s=t2 - t1,
            tick_time_s=t3 - t0,
            active=res.active,
            violated=res.violated,
            max_violation=res.max_violation,
            errors={k: float(v) for k, v in errors.items()},
            alpha_controlled=mf.alpha_controlled,
            alpha_decision=_alpha_decision(mf.alpha_controlled, goal.alpha_observable),
            held=held,
            v_nom=v_nom,
            v_cmd=J @ res.x,
            qd=res.x,
            qd_nom=qd_nom,
        )
        return res.x, rec

    def _context(self, q, J, R, dt: float, obs, goal, qd_now) -> CameraTickContext:
        """What the QP's constraint providers see this tick: the camera Jacobian J (6, dof)
        (its linear and angular rows in the base frame through R), the region's points and
        depths, the intrinsics, the velocity the robot holds."""
        return CameraTickContext(
            q,
            R @ J[:3],
            R @ J[3:],
            dt,
            image_size=self.image_size,
            J_cam=J,
            region_points=obs.points,
            region_depths=self._depths(obs, goal),
            K=self.K,
            qd_now=None if qd_now is None else np.asarray(qd_now, float),
        )

    def _solve(self, objective, providers: list, ctx: CameraTickContext):
        """Build and solve the tick's QP (``last_problem`` keeps it); when the
        acceleration rows make it fail (the command out of one tick's reach), again without
        them. Raises ``InfeasibleTick`` for ``on_infeasible: raise``."""
        s = self.settings

        def run(providers: list):
            problem = build(objective, providers, ctx)
            res = solve(
                problem, self.solver, on_infeasible=s.on_infeasible, slack_weight=s.slack_weight
            )
            return problem, res

        problem, res = run(providers)
        self.last_problem = problem
        if res.status == "failed" and self._accel in providers:  # out of reach: plan past it
            problem, res = run(providers[:-1])
        if res.status != "optimal" and s.on_infeasible == "raise":
            raise InfeasibleTick(problem, res)
        return res

    def _depths(self, obs: RegionObservation, goal: MomentGoal) -> np.ndarray:
        pts = obs.points
        if obs.plane is not None:
            A, B, C = obs.plane
            inv = A * pts[:, 0] + B * pts[:, 1] + C
            return 1.0 / np.maximum(inv, 1e-6)
        # parallel plane at the depth the area implies (a_n is that depth)
        z = goal.z_star * np.sqrt(goal.moments.m00 / obs.moments.m00)
        return np.full(pts.shape[0], z)


def _alpha_decision(controlled: bool, observable: bool) -> str:
    """Why the rotation about the optical axis is servoed or held this tick (the record's
    ``alpha_decision``)."""
    if controlled:
        return "controlled: the desired and current regions have an orientation"
    if not observable:
        return "unobservable: the desired region has no orientation (w_z held)"
    return "lost this frame: the current region has no orientation (w_z held)"
