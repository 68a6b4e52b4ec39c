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

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import replace

import numpy as np

from qpservo.control import feedforward, laws
from qpservo.control.goal import Goal
from qpservo.control.record import TickRecord, tick_record
from qpservo.control.stacks import Cameras, points, stack_cameras
from qpservo.model.camera import SIDES
from qpservo.model.estimator import ProjectionEstimator
from qpservo.model.kinematics import PointKinematics
from qpservo.model.point_mass import KinematicModel, kinematics_of
from qpservo.qp import (
    FieldOfView,
    InfeasibleTick,
    OrientationHold,
    Provider,
    QPProblem,
    QPResult,
    RelationBarrier,
    TickContext,
    ViewStack,
    build,
    make_solver,
    solve,
    velocity_tracking,
)
from qpservo.qp.plan import StackPlan, TickArrays, compile_plan
from qpservo.qp.robot_limits import robot_limits
from qpservo.qp.types import VIEW_MAJOR
from qpservo.qp.yaw_rate import YawRate
from qpservo.settings.controller import ControllerSettings
from relations.names import VIEWS

_MIN_DEPTH_M = 1e-6
#: a tick's problem for a reach row's qd_now (None: none): (problem, barrier values or None)
_Make = Callable[[np.ndarray | None], tuple[QPProblem, np.ndarray | None]]
#: the tick's (2, 4) points array, flattened, is the relations' variable vector
_POINTS_ARE_COLUMNS = SIDES == VIEWS and VIEW_MAJOR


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
        self._estimator_list = [self.estimators[k] for k in SIDES]
        self.solver = make_solver(s.solver)
        self._static: list[Provider] = [
            *robot_limits(model, s),
            FieldOfView(margin_px=s.fov_margin_px, gamma=s.barrier_gamma),
        ]
        if s.hold_orientation:
            self._static.append(OrientationHold())
        # per goal rows: (A, b, the barrier, the providers in order)
        self._barrier_cache: tuple[np.ndarray, np.ndarray, RelationBarrier, list] | None = None
        self._plan_cache: tuple[list, int, StackPlan | None] | None = None
        self._joint_weight_eye = s.joint_weight * np.eye(model.dof)
        self._cams: Cameras | None = None
        self._K: np.ndarray | None = None
        self._p_prev: np.ndarray | None = None
        self._dy_prev: np.ndarray | None = None  # (2, 2) last tick's errors [px]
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
        *,
        learn: Mapping[str, bool] | None = None,
        qd_now: np.ndarray | None = None,
    ) -> tuple[np.ndarray, TickRecord]:
        """One control tick. ``q`` (dof,) [rad]; ``y_peg``/``y_hole`` ``{side: (2,)}`` [px];
        ``dt`` control period [s]; ``learn``: per view, whether ``y_peg`` is a fresh
        measurement the estimator may learn from (default: all; a held, stale or lost
        view's point must not be); ``qd_now`` (dof,) [rad/s] the velocity the robot
        moves at when the command arrives (its speedj reference: the last command, or the
        measured velocity after a stop); with ``settings.joint_acceleration_rad_s2`` set,
        the command stays within one tick's reach of it. Returns the joint velocity
        command (dof,) and the record."""
        t0 = time.perf_counter()
        if dt <= 0:
            raise ValueError(f"dt must be positive, got {dt}")
        for side in SIDES:
            if side not in y_peg or side not in y_hole:
                raise ValueError(f"missing {side} view measurement (peg and hole points needed)")
        q = np.asarray(q, float)
        # (2, 4) [px]: per view u, v of the peg then of the hole (the relation columns)
        pts = points(y_peg, y_hole)
        Y = pts[:, :2]  # (2, 2) [px]
        kin = self._kinematics(q)
        cams = self._estimate(kin.p, Y, dt, learn)
        views = self._views(cams, pts, kin)
        dY = self._errors(Y, goal)
        yaw_rate = self._yaw_rate(goal)
        qd_nom = self._nominal(cams, kin, views, dY, goal, yaw_rate)
        t1 = time.perf_counter()
        qd_meas = None if qd_now is None else np.asarray(qd_now, float)
        make = self._builder(goal, q, kin, dt, views, qd_nom, yaw_rate)
        problem, values = make(qd_meas)
        t2 = time.perf_counter()
        s = self.settings
        problem, res, values, reach_relaxed = self._solve(problem, values, make, qd_meas)
        t3 = time.perf_counter()
        if res.status != "optimal" and s.on_infeasible == "raise":
            raise InfeasibleTick(problem, res)
        times = (t0, t1, t2, t3)
        rec = tick_record(res, problem, views.depth, dY, qd_nom, times, values, reach_relaxed)
        if yaw_rate is not None:
            rec = replace(rec, yaw_rad=goal.yaw_rad, yaw_rate_rad_s=yaw_rate)
        return res.x, rec

    # ------------------------------------------------------------------ steps
    def _solve(
        self, problem: QPProblem, values: np.ndarray | None, make: _Make, qd_now
    ) -> tuple[QPProblem, QPResult, np.ndarray | None, bool]:
        """Solve the tick's QP. When its hard rows conflict within one tick's reach (e.g.
        the first tick, at rest, with the peg inside the field-of-view margin), plan past the
        reach row rather than stop: the speed rows still bound the velocity, the robot takes
        longer to reach it. Returns the problem solved, its result, its barrier values and
        whether the reach row was dropped."""
        s = self.settings
        res = solve(
            problem, self.solver, on_infeasible=s.on_infeasible, slack_weight=s.slack_weight
        )
        if res.status != "failed" or qd_now is None:
            return problem, res, values, False
        relaxed, values2 = make(None)
        res2 = solve(
            relaxed, self.solver, on_infeasible=s.on_infeasible, slack_weight=s.slack_weight
        )
        if res2.status == "failed":
            return problem, res, values, False
        return relaxed, res2, values2, True

    def _estimate(
        self, p: np.ndarray, Y: np.ndarray, dt: float, learn: Mapping[str, bool] | None = None
    ) -> Cameras:
        """Fold this tick's sample (``p`` (3,) [m], ``Y`` (2, 2) [px], views in
        :data:`SIDES` order) into the estimates of the views ``learn`` allows (the paper's
        Lyapunov term uses the last tick's error); return the matrices the law and the QP
        use this tick, stacked."""
        s = self.settings
        p_prev, self._p_prev = self._p_prev, p
        if s.law == "calibrated":
            assert self._M_true is not None
            Ms = tuple(self._M_true[k] for k in SIDES)
        else:
            # only the gradient method's Lyapunov term reads p_dot, dy and K
            lyapunov = s.estimator.method == "gradient"
            p_dot = (p - p_prev) / dt if lyapunov and p_prev is not None else None
            dY = self._dy_prev if lyapunov else None
            for i, est in enumerate(self._estimator_list):
                if learn is not None and not learn.get(SIDES[i], True):
                    continue  # a stale or held point: nothing new to learn
                if dY is None:
                    est.update(p, Y[i], dt=dt)
                else:
                    est.update(p, Y[i], dt=dt, p_dot=p_dot, dy=dY[i], K=self._K)
            Ms = (self._estimator_list[0].M, self._estimator_list[1].M)
        c = self._cams
        if c is None or c.Ms[0] is not Ms[0] or c.Ms[1] is not Ms[1]:
            self._cams = c = stack_cameras(Ms)
        return c

    def _views(self, cams: Cameras, pts: np.ndarray, kin: PointKinematics) -> ViewStack:
        """Both views at once (``pts`` (2, 4) [px] peg and hole points per view):
        ``D_hat(y)`` (2, 2, 3), depths (2,) and image Jacobians ``D_hat J_p / z_hat`` (4, n)."""
        Y = pts[:, :2]
        D = cams.P2 - Y[:, :, None] * cams.p3b
        z = np.maximum(cams.p3 @ kin.p + cams.m34, _MIN_DEPTH_M)
        Dz = D / z[:, None, None]  # (2, 2, 3), also the Gauss-Newton metric's
        s = pts.reshape(-1) if _POINTS_ARE_COLUMNS else None
        return ViewStack(
            SIDES, Y, pts[:, 2:], D, z, np.dot(Dz.reshape(-1, 3), kin.J_p), s=s, D_over_z=Dz
        )

    def _errors(self, Y: np.ndarray, goal: Goal) -> np.ndarray:
        """``dy`` (2, 2) [px] per view (masked), also kept for the next tick's estimation."""
        ys = goal.y_star
        dY = Y - np.array((ys[SIDES[0]][:2], ys[SIDES[1]][:2]), dtype=float)
        if goal.mask is not None:
            dY *= np.array([goal.mask.get(k, (1.0, 1.0)) for k in SIDES], dtype=float)
        self._dy_prev = dY
        return dY

    @property
    def _yaw_axis(self) -> np.ndarray:
        """The hole's axis out of the opening (3,) (base frame): ``-insertion_axis``."""
        return -np.asarray(self.settings.insertion_axis, float)

    def _yaw_rate(self, goal: Goal) -> float | None:
        """This tick's rate about the hole's axis [rad/s] (``laws.yaw_rate`` of the goal's
        measured yaw), or None when the orientation is held (no yaw measured, the goal
        holds it, the servo is off or the orientation is not held at all)."""
        s = self.settings
        if goal.yaw_rad is None or goal.hold_yaw or not (s.yaw_servo and s.hold_orientation):
            return None
        return laws.yaw_rate(goal.yaw_rad, gain=s.yaw_gain, max_rate_rad_s=s.yaw_rate_max_rad_s)

    def _nominal(
        self,
        cams: Cameras,
        kin: PointKinematics,
        vs: ViewStack,
        dY: np.ndarray,
        goal: Goal,
        yaw_rate: float | None = None,
    ) -> np.ndarray:
        """The nominal joint velocity (n,): the law's ``p_dot``, the insertion feed-forward,
        then damped least squares with the orientation held (turning at ``yaw_rate``
        [rad/s] about the hole's axis when given)."""
        s = self.settings
        if s.law == "adaptive":
            K = self._gain(cams, vs.y_peg, kin.p)
            v = laws.eq21_sum(vs.D, cams.p3, dY, K)
            if s.law_metric == "gauss_newton":
                S = laws.gauss_newton_matrix(vs.D, vs.depth, D_over_z=vs.D_over_z)
                v = laws.solve_spd(S, v)
        else:
            Ms = dict(zip(SIDES, cams.Ms, strict=True))
            yp = dict(zip(SIDES, vs.y_peg, strict=True))
            v = laws.calibrated_ibvs(Ms, kin.p, yp, goal.y_star, gain=s.gain, mask=goal.mask)
        if goal.feedforward_m_s is not None:
            ff = self._feedforward(goal, vs)
            nff = math.sqrt(ff @ ff)  # (np.linalg.norm's value, without its overhead)
            if nff > 0:
                a = ff / nff
                v = v - a * (a @ v) + ff
        if not s.hold_orientation:
            return laws.joint_velocity(v, kin.J_p)
        if yaw_rate is not None:
            axis = self._yaw_axis
            omega = yaw_rate * axis / math.sqrt(axis @ axis)
            J = kin.J if kin.J is not None else np.concatenate([kin.J_p, kin.J_w])
            return laws.held_joint_velocity(v, J, omega=omega)
        if kin.J is None:
            return laws.joint_velocity(v, kin.J_p, kin.J_w)
        return laws.held_joint_velocity(v, kin.J)

    def _feedforward(self, goal: Goal, vs: ViewStack) -> np.ndarray:
        """The goal's feed-forward (3,) [m/s], turned (``feedforward.image_neutral``) so that
        the image rows of ``goal.neutral`` (default: those its mask servoes) do not see it."""
        ff = np.asarray(goal.feedforward_m_s, float)
        tilt = self.settings.insertion_feedforward_tilt_max_rad
        rows = goal.neutral if goal.neutral is not None else goal.mask
        if tilt <= 0.0 or rows is None:
            return ff
        keep = np.array([rows.get(k, (1.0, 1.0)) for k in SIDES], dtype=float).reshape(-1) > 0
        if not keep.any():
            return ff
        J = np.asarray(vs.D_over_z).reshape(-1, 3)[keep]
        return feedforward.image_neutral(ff, J, max_tilt_rad=tilt)

    def _gain(self, cams: Cameras, Y: np.ndarray, p: np.ndarray) -> np.ndarray:
        """``K`` (2, 2): ``gain I`` for the Gauss-Newton metric, else fixed at the first tick."""
        s = self.settings
        if self._K is not None:
            return self._K
        if s.law_metric == "gauss_newton" or not s.gain_normalisation:
            self._K = s.gain * np.eye(2)
        else:
            Ms = dict(zip(SIDES, cams.Ms, strict=True))
            self._K = laws.normalised_gain(Ms, dict(zip(SIDES, Y, strict=True)), p, gain=s.gain)
        return self._K

    def _builder(self, goal, q, kin, dt, views, qd_nom, yaw_rate) -> _Make:
        """The tick's problem as a function of the reach row's ``qd_now`` (None: no reach
        row): through the compiled plan of the goal's providers when there is one, else
        through the providers (``build``). It returns the problem and the relation
        barrier's values ``b - A s`` [px] (None without relation rows)."""
        barrier, providers = self._providers_for(goal)
        plan = self._plan_of(providers, q.shape[0])
        s = self.settings
        W = None
        if s.objective == "task":
            W = np.dot(kin.J_p.T, kin.J_p) + self._joint_weight_eye
        objective = velocity_tracking(
            qd_nom, weight=W, regularisation=s.velocity_weight_regularisation
        )
        yaw_row = None if yaw_rate is None else YawRate(self._yaw_axis, yaw_rate)
        omega = None if yaw_row is None else yaw_row.omega
        if plan is not None:
            J_p, J_w, B, s_vec = kin.J_p, kin.J_w, views.B, views.s_vector()

            def planned(qd_now):
                arrays = TickArrays(q, J_p, J_w, dt, B, s_vec, qd_now)
                P, values = plan.build(objective, arrays, omega=omega)
                self.last_problem = P
                return P, None if barrier is None else plan.values_of(barrier, values)

            return planned
        if yaw_row is not None:  # the hold's row turns about the hole's axis
            providers = [yaw_row if isinstance(p, OrientationHold) else p for p in providers]

        def through_providers(qd_now):
            ctx = TickContext(q, kin.J_p, kin.J_w, dt, views, s.image_size, qd_now)
            P = self.last_problem = build(objective, providers, ctx)
            return P, None if barrier is None else barrier.values(ctx)

        return through_providers

    def _plan_of(self, providers: list[Provider], n: int) -> StackPlan | None:
        """The compiled plan of ``providers`` (kept while the list is the same), or None
        when one of them is of a kind the plan does not know."""
        c = self._plan_cache
        if c is None or c[0] is not providers or c[1] != n:
            plan = compile_plan(providers, n=n, sides=SIDES, image_size=self.settings.image_size)
            self._plan_cache = c = (providers, n, plan)
        return c[2]

    def _providers_for(self, goal: Goal) -> tuple[RelationBarrier | None, list[Provider]]:
        """The relation rows of ``goal`` (rebuilt only when the goal's rows change) and the
        providers in order (the relation rows first)."""
        if goal.A.shape[0] == 0:
            return None, self._static
        c = self._barrier_cache
        if c is None or c[0] is not goal.A or c[1] is not goal.b:
            barrier = RelationBarrier(goal.A, goal.b, gamma=self.settings.barrier_gamma)
            self._barrier_cache = c = (goal.A, goal.b, barrier, [barrier, *self._static])
        return c[2], c[3]
