"""One controller tick: estimation + nominal law + QP build + solve -> joint velocity.

Example::

    servo = StereoServo(model, M0_left, M0_right, ControllerSettings())
    qd, rec = servo.tick(q, {"left": y_l, "right": y_r}, {"left": h_l, "right": h_r},
                         goal, dt=1/30)

The controller reads only measurements (image points of peg and hole per view), the joint
state ``q`` and its own kinematic model (the tracked point ``p(q)`` with its approximate
offset). It never reads simulator truth; the calibrated baseline is given the true
matrices explicitly (``law="calibrated"``, ``M_true=...``).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from qpservo.control import laws
from qpservo.model.camera import SIDES, depth, interaction
from qpservo.model.estimator import ProjectionEstimator
from qpservo.qp import (
    CartesianSpeed,
    FieldOfView,
    InfeasibleTick,
    JointPositionLimit,
    JointVelocityLimit,
    OrientationHold,
    Provider,
    QPProblem,
    RelationBarrier,
    TickContext,
    View,
    build,
    make_solver,
    solve,
    velocity_tracking,
)
from qpservo.qp.relation_barrier import as_inequalities
from qpservo.settings.controller import ControllerSettings


class KinematicModel(Protocol):
    """What the controller needs of a robot model (``qpservo.model.kinematics.RobotModel``)."""

    @property
    def dof(self) -> int: ...
    @property
    def q_min(self) -> np.ndarray: ...
    @property
    def q_max(self) -> np.ndarray: ...
    @property
    def qd_max(self) -> np.ndarray: ...

    def point(self, q: np.ndarray) -> np.ndarray: ...
    def point_jacobian(self, q: np.ndarray) -> np.ndarray: ...
    def frame_jacobian(self, q: np.ndarray) -> np.ndarray: ...


class PointMassModel:
    """A free point moved by its velocity (``q = p``, ``J_p = I``, no orientation): the
    kinematic stereo simulation's "robot"."""

    def __init__(self, *, qd_max: float = 1.0, extent_m: float = 10.0) -> None:
        self.dof = 3
        self.q_min = np.full(3, -extent_m)
        self.q_max = np.full(3, extent_m)
        self.qd_max = np.full(3, qd_max)

    def point(self, q: np.ndarray) -> np.ndarray:
        return np.asarray(q, float).copy()

    def point_jacobian(self, q: np.ndarray) -> np.ndarray:
        return np.eye(3)

    def frame_jacobian(self, q: np.ndarray) -> np.ndarray:
        return np.vstack([np.eye(3), np.zeros((3, 3))])


@dataclass(frozen=True)
class Goal:
    """What one tick servos to: per-view pixel targets, the relation rows kept (``A s <= b``
    over the 8 relation columns), an optional error mask per view and a Cartesian
    feed-forward velocity (insertion)."""

    y_star: Mapping[str, np.ndarray]
    A: np.ndarray = field(default_factory=lambda: np.zeros((0, 8)))
    b: np.ndarray = field(default_factory=lambda: np.zeros(0))
    mask: Mapping[str, np.ndarray] | None = None
    feedforward_m_s: np.ndarray | None = None
    name: str = ""

    @classmethod
    def with_relations(cls, y_star: Mapping[str, np.ndarray], compiled: Any, **kw) -> Goal:
        """A goal keeping a ``relations.Compiled``'s inequalities (or an ``(A, b)`` pair)."""
        A, b = as_inequalities(compiled)
        return cls(y_star, A, b, **kw)


@dataclass(frozen=True)
class TickRecord:
    """Log record of one tick."""

    status: str  # optimal | infeasible | failed
    solver_status: str
    solve_time_s: float
    build_time_s: float
    tick_time_s: float
    active: tuple[str, ...]
    violated: tuple[str, ...]
    max_slack: float  # largest slack of the least-violating QP [units of qd]
    slack_px: dict[str, float]  # per row with slack: the slack in the row's own units
    max_violation: float
    depth_m: dict[str, float]  # estimated depth per view
    error_px: dict[str, float]  # ||y - y*|| per view
    barrier_min_px: float  # smallest relation value h = b - A s (inf when none)
    qd: np.ndarray
    qd_nom: np.ndarray


class StereoServo:
    """Adaptive (or calibrated) stereo visual servo with a per-tick constraint QP.

    ``model``: a :class:`KinematicModel` (``RobotModel`` for the UR3e). ``M0_left``,
    ``M0_right``: nominal (rough) projection matrices (3, 4) the estimates start from.
    ``M_true``: only for ``settings.law == "calibrated"`` (the baseline)."""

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
        self._K: np.ndarray | None = None
        self._p_prev: np.ndarray | None = None
        self._dy_prev: dict[str, np.ndarray] = {}
        #: the last tick's built QP (inspect rows/slacks with ``.describe(qd)``)
        self.last_problem: QPProblem | None = None

    # ------------------------------------------------------------------ public
    def estimates(self) -> dict[str, np.ndarray]:
        """Current estimated matrices ``{side: M_hat (3, 4)}`` (``||p3|| = 1``)."""
        return {k: e.M for k, e in self.estimators.items()}

    def models_in_use(self) -> dict[str, np.ndarray]:
        """The matrices the law and the QP use this tick (true ones for the baseline)."""
        if self.settings.law == "calibrated":
            assert self._M_true is not None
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
        s = self.settings
        if dt <= 0:
            raise ValueError(f"dt must be positive, got {dt}")
        for side in SIDES:
            if side not in y_peg or side not in y_hole:
                raise ValueError(f"missing {side} view measurement (peg and hole points needed)")
        q = np.asarray(q, float)
        yp = {k: np.asarray(y_peg[k], float)[:2] for k in SIDES}
        yh = {k: np.asarray(y_hole[k], float)[:2] for k in SIDES}
        p = self.model.point(q)
        J_p = self.model.point_jacobian(q)
        J_w = self.model.frame_jacobian(q)[3:]

        # 1. estimation (uses last tick's error for the paper's Lyapunov term)
        p_dot = None if self._p_prev is None else (p - self._p_prev) / dt
        if s.law == "adaptive":
            for side, est in self.estimators.items():
                est.update(p, yp[side], dt=dt, p_dot=p_dot, dy=self._dy_prev.get(side), K=self._K)
        self._p_prev = p
        Ms = (
            self._M_true
            if s.law == "calibrated"
            else {k: e._M for k, e in self.estimators.items()}  # read-only use, no copies
        )
        assert Ms is not None
        Ds = {k: interaction(Ms[k], yp[k]) for k in SIDES}
        zs = {k: max(depth(Ms[k], p), 1e-6) for k in SIDES}

        # 2. nominal law
        dy = {k: yp[k] - np.asarray(goal.y_star[k], float)[:2] for k in SIDES}
        if goal.mask is not None:
            dy = {k: dy[k] * goal.mask.get(k, 1.0) for k in SIDES}
        self._dy_prev = dy
        if s.law == "adaptive":
            if s.law_metric == "gauss_newton":
                self._K = s.gain * np.eye(2)
            elif self._K is None:
                self._K = (
                    laws.normalised_gain(Ms, yp, p, s.gain)
                    if s.gain_normalisation
                    else s.gain * np.eye(2)
                )
            # eq. 21 (laws.adaptive_stereo), with this tick's D_hat computed once
            K = self._K
            w: np.ndarray = np.zeros(3)
            S = np.zeros((3, 3))
            for k in SIDES:
                Kdy = K @ dy[k]
                w -= Ds[k].T @ Kdy + 0.5 * Ms[k][2, :3] * (dy[k] @ Kdy)
                S += Ds[k].T @ Ds[k] / zs[k]
            if s.law_metric == "gauss_newton":
                S[np.diag_indices(3)] += 1e-3 * np.trace(S) / 3.0
                w = np.linalg.solve(S, w)  # laws.gauss_newton_metric(...) @ w
            v = w
        else:
            v = laws.calibrated_ibvs(Ms, p, yp, goal.y_star, s.gain, mask=goal.mask)
        if goal.feedforward_m_s is not None:
            ff = np.asarray(goal.feedforward_m_s, float)
            nff = np.linalg.norm(ff)
            if nff > 0:
                a = ff / nff
                v = v - a * (a @ v) + ff
        qd_nom = laws.joint_velocity(v, J_p, J_w if s.hold_orientation else None)

        # 3. QP build
        t1 = time.perf_counter()
        views = {k: View(yp[k], yh[k], Ds[k], zs[k], Ds[k] @ J_p / zs[k]) for k in SIDES}
        ctx = TickContext(q, J_p, J_w, dt, views, (s.image_size[0], s.image_size[1]))
        providers: list[Provider] = list(self._static)
        barrier = self._barrier_for(goal)
        if barrier is not None:
            providers.insert(0, barrier)
        W = None
        if s.objective == "task":
            W = J_p.T @ J_p + s.joint_weight * np.eye(J_p.shape[1])
        objective = velocity_tracking(
            qd_nom, weight=W, regularisation=s.velocity_weight_regularisation
        )
        problem = build(objective, providers, ctx)
        self.last_problem = problem
        t2 = time.perf_counter()
        # 4. solve
        res = solve(
            problem, self.solver, on_infeasible=s.on_infeasible, slack_weight=s.slack_weight
        )
        t3 = time.perf_counter()
        if res.status != "optimal" and s.on_infeasible == "raise":
            raise InfeasibleTick(problem, res)
        hmin = float(np.min(barrier.values(ctx))) if barrier is not None else float("inf")
        rec = TickRecord(
            status=res.status,
            solver_status=res.solver_status,
            solve_time_s=t3 - t2,
            build_time_s=t2 - t1,
            tick_time_s=t3 - t0,
            active=res.active,
            violated=res.violated,
            max_slack=float(np.max(res.slack)) if res.slack.size else 0.0,
            slack_px={
                problem.labels[i]: float(res.slack[i] * problem.row_scale[i])
                for i in np.flatnonzero(res.slack > 0)
            },
            max_violation=res.max_violation,
            depth_m={k: views[k].depth for k in SIDES},
            error_px={k: float(np.linalg.norm(dy[k])) for k in SIDES},
            barrier_min_px=hmin,
            qd=res.x,
            qd_nom=qd_nom,
        )
        return res.x, rec

    def _barrier_for(self, goal: Goal) -> RelationBarrier | None:
        if goal.A.shape[0] == 0:
            return None
        c = self._barrier_cache
        if c is None or c[0] is not goal.A or c[1] is not goal.b:
            barrier = RelationBarrier(goal.A, goal.b, gamma=self.settings.barrier_gamma)
            self._barrier_cache = c = (goal.A, goal.b, barrier)
        return c[2]
