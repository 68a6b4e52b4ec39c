"""One controller tick: estimation + nominal law + QP build + solve -> joint velocity.

Example::

    servo = StereoServo(model, M0_left, M0_right, ControllerSettings())
    qd, rec = servo.tick(q, {"left": y_l, "right": y_r}, {"left": h_l, "right": h_r},
                         goal, dt=1/30)

The controller reads only measurements (image points of peg and hole per view), the joint
state ``q`` and its own kinematic model (the tracked point ``p(q)`` with its approximate
offset). It never reads simulator truth; the calibrated baseline is given the true
matrices explicitly (``law="calibrated"``, ``M_true=...``).

A tick is four steps, each a method: :meth:`StereoServo._estimate` (fold this tick's
sample into both cameras' estimates), :meth:`StereoServo._nominal` (the law of
:mod:`qpservo.control.laws`, given the interaction matrices computed once),
:meth:`StereoServo._build` (the QP of :mod:`qpservo.qp`) and the solve, then the record.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from qpservo.control import laws
from qpservo.control.goal import Goal
from qpservo.control.record import TickRecord
from qpservo.model.camera import SIDES
from qpservo.model.estimator import ProjectionEstimator
from qpservo.model.kinematics import PointKinematics
from qpservo.model.point_mass import KinematicModel, kinematics_of
from qpservo.qp import (
    CartesianSpeed,
    FieldOfView,
    InfeasibleTick,
    JointPositionLimit,
    JointVelocityLimit,
    OrientationHold,
    Provider,
    QPProblem,
    QPResult,
    RelationBarrier,
    TickContext,
    View,
    build,
    make_solver,
    solve,
    velocity_tracking,
)
from qpservo.settings.controller import ControllerSettings

_MIN_DEPTH_M = 1e-6


class _Views(NamedTuple):
    """This tick's per-view quantities, views stacked in :data:`SIDES` order."""

    D: np.ndarray  # (2, 2, 3) depth-independent interaction D_hat(y)
    p3: np.ndarray  # (2, 3) third rows' left blocks of the matrices in use
    z: np.ndarray  # (2,) estimated depths [m]
    B: np.ndarray  # (2, 2, n) image Jacobians D_hat J_p / z_hat [px/rad]


class StereoServo:
    """Adaptive (or calibrated) stereo visual servo with a per-tick constraint QP.

    ``model``: a :class:`~qpservo.model.point_mass.KinematicModel` (``RobotModel`` for the
    UR3e). ``M0_left``, ``M0_right``: nominal (rough) projection matrices (3, 4) the
    estimates start from. ``M_true``: only for ``settings.law == "calibrated"`` (the
    baseline)."""

    def __init__(
        self,
        model: KinematicModel,
        M0_left: np.ndarray,
        M0_right: np.ndarray,
        settings: ControllerSettings | None = None,
        *,
        M_true: Mapping[str, np.ndarray] | None = None,
    ) -> None:
        self.model = model
        self._kinematics = kinematics_of(model)
        self.settings = s = settings or ControllerSettings()
        if s.law == "calibrated" and M_true is None:
            raise ValueError("law='calibrated' needs the true matrices: pass M_true={side: M}")
        self._M_true = (
            None if M_true is None else {k: np.asarray(v, float) for k, v in M_true.items()}
        )
        self.estimators = {
            "left": ProjectionEstimator(M0_left, s.estimator),
            "right": ProjectionEstimator(M0_right, s.estimator),
        }
        self.solver = make_solver(s.solver)
        self._static: list[Provider] = [
            JointVelocityLimit(model.qd_max),
            JointPositionLimit(
                model.q_min,
                model.q_max,
                margin_rad=s.joint_position_margin_rad,
                gain=s.joint_position_gain,
            ),
            CartesianSpeed(s.max_speed_m_s),
            FieldOfView(margin_px=s.fov_margin_px, gamma=s.barrier_gamma),
        ]
        if s.hold_orientation:
            self._static.append(OrientationHold())
        self._barrier_cache: tuple[np.ndarray, np.ndarray, RelationBarrier] | None = None
        self._eye = np.eye(model.dof)
        self._K: np.ndarray | None = None
        self._p_prev: np.ndarray | None = None
        self._dy_prev: dict[str, np.ndarray] = {}
        #: the last tick's built QP (inspect rows/slacks with ``.describe(qd)``)
        self.last_problem: QPProblem | None = None

    # ------------------------------------------------------------------ public
    def estimates(self) -> dict[str, np.ndarray]:
        """Current estimated matrices ``{side: M_hat (3, 4)}`` (``||p3|| = 1``, read-only)."""
        return {k: e.M for k, e in self.estimators.items()}

    def models_in_use(self) -> dict[str, np.ndarray]:
        """The matrices the law and the QP use this tick (true ones for the baseline)."""
        if self._M_true is not None and self.settings.law == "calibrated":
            return self._M_true
        return self.estimates()

    @property
    def gain_matrix(self) -> np.ndarray | None:
        """The law's ``K`` (2, 2), fixed at the first tick (None before it)."""
        return self._K

    def tick(
        self,
        q: np.ndarray,
        y_peg: Mapping[str, np.ndarray],
        y_hole: Mapping[str, np.ndarray],
        goal: Goal,
        dt: float,
    ) -> tuple[np.ndarray, TickRecord]:
        """One control tick. ``q`` (dof,) [rad]; ``y_peg``/``y_hole`` ``{side: (2,)}`` [px];
        ``dt`` control period [s]. Returns the joint velocity command (dof,) and the record."""
        t0 = time.perf_counter()
        if dt <= 0:
            raise ValueError(f"dt must be positive, got {dt}")
        for side in SIDES:
            if side not in y_peg or side not in y_hole:
                raise ValueError(f"missing {side} view measurement (peg and hole points needed)")
        q = np.asarray(q, float)
        Y = np.array([np.asarray(y_peg[k], float)[:2] for k in SIDES])  # (2, 2) [px]
        yh = {k: np.asarray(y_hole[k], float)[:2] for k in SIDES}
        kin = self._kinematics(q)
        Ms = self._estimate(kin.p, Y, dt)
        vs = self._views(Ms, Y, kin)
        dY = self._errors(Y, goal)
        qd_nom = self._nominal(Ms, kin, Y, vs, dY, goal)
        t1 = time.perf_counter()
        views = {k: View(Y[i], yh[k], vs.D[i], vs.z[i], vs.B[i]) for i, k in enumerate(SIDES)}
        ctx = TickContext(q, kin.J_p, kin.J_w, dt, views, self.settings.image_size)
        barrier = self._barrier_for(goal)
        problem = self._build(ctx, qd_nom, barrier)
        t2 = time.perf_counter()
        s = self.settings
        res = solve(
            problem, self.solver, on_infeasible=s.on_infeasible, slack_weight=s.slack_weight
        )
        t3 = time.perf_counter()
        if res.status != "optimal" and s.on_infeasible == "raise":
            raise InfeasibleTick(problem, res)
        rec = self._record(res, problem, ctx, vs, dY, qd_nom, (t0, t1, t2, t3), barrier)
        return res.x, rec

    # ------------------------------------------------------------------ steps
    def _estimate(self, p: np.ndarray, Y: np.ndarray, dt: float) -> Mapping[str, np.ndarray]:
        """Fold this tick's sample (``p`` (3,) [m], ``Y`` (2, 2) [px], views in
        :data:`SIDES` order) into both estimates (the paper's Lyapunov term uses the last
        tick's error); return the matrices the law and the QP use this tick."""
        s = self.settings
        p_dot = None if self._p_prev is None else (p - self._p_prev) / dt
        self._p_prev = p
        if s.law == "calibrated":
            assert self._M_true is not None
            return self._M_true
        for i, (side, est) in enumerate(self.estimators.items()):
            est.update(p, Y[i], dt=dt, p_dot=p_dot, dy=self._dy_prev.get(side), K=self._K)
        return {k: e.M for k, e in self.estimators.items()}

    def _views(self, Ms: Mapping[str, np.ndarray], Y: np.ndarray, kin: PointKinematics) -> _Views:
        """Both views at once: ``D_hat(y)`` (2, 2, 3), depths (2,) and image Jacobians
        ``D_hat J_p / z_hat`` (2, 2, n)."""
        Mst = np.array([Ms[k] for k in SIDES])  # (2, 3, 4)
        p3 = Mst[:, 2, :3]
        D = Mst[:, :2, :3] - Y[:, :, None] * p3[:, None, :]
        z = np.maximum(p3 @ kin.p + Mst[:, 2, 3], _MIN_DEPTH_M)
        n = kin.J_p.shape[1]
        B = (D.reshape(-1, 3) @ kin.J_p).reshape(-1, 2, n) / z[:, None, None]
        return _Views(D, p3, z, B)

    def _errors(self, Y: np.ndarray, goal: Goal) -> np.ndarray:
        """``dy`` (2, 2) [px] per view (masked), also kept for the next tick's estimation."""
        dY = Y - np.array([np.asarray(goal.y_star[k], float)[:2] for k in SIDES])
        if goal.mask is not None:
            dY *= np.array([goal.mask.get(k, (1.0, 1.0)) for k in SIDES], dtype=float)
        self._dy_prev = dict(zip(SIDES, dY, strict=True))
        return dY

    def _nominal(
        self, Ms, kin: PointKinematics, Y: np.ndarray, vs: _Views, dY: np.ndarray, goal: Goal
    ) -> np.ndarray:
        """The nominal joint velocity (n,): the law's ``p_dot``, the insertion feed-forward,
        then damped least squares with the orientation held."""
        s = self.settings
        if s.law == "adaptive":
            K = self._gain(Ms, Y, kin.p)
            v = laws.eq21_sum(vs.D, vs.p3, dY, K)
            if s.law_metric == "gauss_newton":
                v = laws.solve_spd(laws.gauss_newton_matrix(vs.D, vs.z), v)
        else:
            yp = dict(zip(SIDES, Y, strict=True))
            v = laws.calibrated_ibvs(Ms, kin.p, yp, goal.y_star, s.gain, mask=goal.mask)
        if goal.feedforward_m_s is not None:
            ff = np.asarray(goal.feedforward_m_s, float)
            nff = np.linalg.norm(ff)
            if nff > 0:
                a = ff / nff
                v = v - a * (a @ v) + ff
        return laws.joint_velocity(v, kin.J_p, kin.J_w if s.hold_orientation else None)

    def _gain(self, Ms, Y: np.ndarray, p: np.ndarray) -> np.ndarray:
        """``K`` (2, 2): ``gain I`` for the Gauss-Newton metric, else fixed at the first tick."""
        s = self.settings
        if self._K is not None:
            return self._K
        if s.law_metric == "gauss_newton":
            self._K = s.gain * np.eye(2)
        else:
            self._K = (
                laws.normalised_gain(Ms, dict(zip(SIDES, Y, strict=True)), p, s.gain)
                if s.gain_normalisation
                else s.gain * np.eye(2)
            )
        return self._K

    def _build(
        self, ctx: TickContext, qd_nom: np.ndarray, barrier: RelationBarrier | None
    ) -> QPProblem:
        s = self.settings
        providers: list[Provider] = list(self._static)
        if barrier is not None:
            providers.insert(0, barrier)
        W = None
        if s.objective == "task":
            W = ctx.J_p.T @ ctx.J_p + s.joint_weight * self._eye
        objective = velocity_tracking(
            qd_nom, weight=W, regularisation=s.velocity_weight_regularisation
        )
        problem = build(objective, providers, ctx)
        self.last_problem = problem
        return problem

    def _barrier_for(self, goal: Goal) -> RelationBarrier | None:
        """The relation rows of ``goal`` (rebuilt only when the goal's rows change)."""
        if goal.A.shape[0] == 0:
            return None
        c = self._barrier_cache
        if c is None or c[0] is not goal.A or c[1] is not goal.b:
            barrier = RelationBarrier(goal.A, goal.b, gamma=self.settings.barrier_gamma)
            self._barrier_cache = c = (goal.A, goal.b, barrier)
        return c[2]

    def _record(
        self,
        res: QPResult,
        problem: QPProblem,
        ctx: TickContext,
        vs: _Views,
        dY: np.ndarray,
        qd_nom: np.ndarray,
        times: tuple[float, float, float, float],
        barrier: RelationBarrier | None,
    ) -> TickRecord:
        t0, t1, t2, t3 = times
        hmin = float(np.min(barrier.values(ctx))) if barrier is not None else float("inf")
        slack_rows = np.flatnonzero(res.slack > 0) if res.status != "optimal" else ()
        err = np.sqrt((dY * dY).sum(axis=1))
        return TickRecord(
            status=res.status,
            solver_status=res.solver_status,
            solve_time_s=t3 - t2,
            build_time_s=t2 - t1,
            tick_time_s=t3 - t0,
            result=res,
            max_slack=float(np.max(res.slack)) if res.slack.size else 0.0,
            slack_px={
                problem.labels[i]: float(res.slack[i] * problem.row_scale[i]) for i in slack_rows
            },
            max_violation=res.max_violation,
            depth_m={k: float(vs.z[i]) for i, k in enumerate(SIDES)},
            error_px={k: float(err[i]) for i, k in enumerate(SIDES)},
            barrier_min_px=hmin,
            qd=res.x,
            qd_nom=qd_nom,
        )
