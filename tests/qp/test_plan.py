"""The compiled stacking (``qpservo.qp.plan``) against the providers' own ``build`` + ``solve``
(the second formulation): the same problem, command, barrier values and infeasibility
report on random ticks; unknown kinds get no plan; the servo falls back to the providers."""

import numpy as np
import pytest

from qpservo.control import Goal, StereoServo
from qpservo.model.camera import project
from qpservo.model.point_mass import PointMassModel
from qpservo.qp import (
    CartesianSpeed,
    Constraint,
    FieldOfView,
    JointAccelerationLimit,
    JointPositionLimit,
    JointVelocityLimit,
    OrientationHold,
    RelationBarrier,
    TickContext,
    ViewStack,
    build,
    make_solver,
    solve,
    velocity_tracking,
)
from qpservo.qp.plan import TickArrays, compile_plan
from qpservo.qp.yaw_rate import YawRate
from qpservo.settings.controller import ControllerSettings
from qpservo.testing import kinsim

SIDES = ("left", "right")
SIZE = (640, 480)


def random_tick(rng, n=6, qd_now=True):
    """A context with random (but plausible) views, Jacobians and joint state."""
    y_peg = rng.uniform(30, 450, size=(2, 2))
    y_hole = rng.uniform(30, 450, size=(2, 2))
    B = rng.normal(scale=300, size=(4, n))
    views = ViewStack(SIDES, y_peg, y_hole, rng.normal(size=(2, 2, 3)), rng.uniform(0.5, 1, 2), B)
    J = rng.normal(scale=0.3, size=(6, n))
    q = rng.uniform(-2, 2, size=n)
    now = rng.uniform(-0.5, 0.5, size=n) if qd_now else None
    return TickContext(q, J[:3], J[3:], 1 / 30, views, SIZE, now)


def providers_for(rng, n=6, relation_rows=5, hold=True):
    lim = np.full(n, np.pi)
    out = [
        RelationBarrier(
            rng.normal(size=(relation_rows, 8)), rng.normal(size=relation_rows) * 80, gamma=2.0
        ),
        JointVelocityLimit(np.full(n, 1.5)),
        JointPositionLimit(-lim, lim, margin_rad=0.02, gain=0.5),
        CartesianSpeed(0.1),
        JointAccelerationLimit(4.0, np.full(n, 1.5)),
        FieldOfView(margin_px=20, gamma=1.5),
    ]
    return out + [OrientationHold()] if hold else out


def assert_same_problem(P, Q):
    for f in ("C", "upper", "lower", "row_scale", "H", "c", "G", "h", "A", "b", "lb", "ub"):
        a, b = getattr(P, f), getattr(Q, f)
        assert a.shape == b.shape, f
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-12, err_msg=f)
    assert P.labels == Q.labels and P.eq_labels == Q.eq_labels
    assert P.slack_parts == Q.slack_parts and P.label_parts == Q.label_parts


@pytest.mark.parametrize("seed", range(12))
def test_the_plan_builds_the_providers_problem_and_the_same_command(seed):
    rng = np.random.default_rng(seed)
    n = 6 if seed % 3 else 4
    providers = providers_for(rng, n, relation_rows=(0, 3, 12)[seed % 3], hold=seed % 4 != 1)
    plan = compile_plan(providers, n=n, sides=SIDES, image_size=SIZE)
    assert plan is not None
    solver = make_solver("daqp")
    for k in range(8):
        ctx = random_tick(rng, n, qd_now=k % 2 == 0)
        J = ctx.J_p
        objective = velocity_tracking(
            rng.normal(size=n), weight=J.T @ J + 1e-3 * np.eye(n), regularisation=1e-6
        )
        P = build(objective, providers, ctx)
        Q, values = plan.build(objective, TickArrays.of(ctx))
        assert_same_problem(Q, P)
        if providers[0].A.shape[0]:
            np.testing.assert_allclose(
                plan.values_of(providers[0], values),
                providers[0].values(ctx),
                rtol=1e-14,
                atol=1e-12,
            )
        r_p, r_q = solve(P, solver), solve(Q, solver)
        assert r_p.status == r_q.status
        np.testing.assert_allclose(r_q.x, r_p.x, rtol=0, atol=1e-12)
        assert r_q.violated == r_p.violated and r_q.active == r_p.active
        np.testing.assert_allclose(r_q.slack, r_p.slack, atol=1e-9)


def test_the_yaw_rate_replaces_the_hold_as_the_yawrate_provider_does():
    rng = np.random.default_rng(5)
    providers = providers_for(rng)
    plan = compile_plan(providers, n=6, sides=SIDES, image_size=SIZE)
    ctx = random_tick(rng)
    yaw = YawRate(np.array([0.0, 0.0, 1.0]), 0.07)
    swapped = [yaw if isinstance(p, OrientationHold) else p for p in providers]
    objective = velocity_tracking(rng.normal(size=6))
    P = build(objective, swapped, ctx)
    Q, _ = plan.build(objective, TickArrays.of(ctx), omega=yaw.omega)
    assert_same_problem(Q, P)
    np.testing.assert_array_equal(Q.b, [0.0, 0.0, 0.07])


def test_infeasible_ticks_are_reported_as_the_providers_report_them():
    """A relation the field of view cannot allow: the same least-violating command, slack
    and violated rows through the plan as through the providers."""
    rng = np.random.default_rng(7)
    n = 6
    A = np.zeros((2, 8))
    A[0, 0], A[1, 0] = 1.0, -1.0  # u_peg_l <= -50 and u_peg_l >= 700 -50: impossible
    providers = [RelationBarrier(A, np.array([-50.0, -700.0]), gamma=2.0)]
    providers += providers_for(rng, n, relation_rows=1)[1:]
    plan = compile_plan(providers, n=n, sides=SIDES, image_size=SIZE)
    solver = make_solver("daqp")
    for policy in ("least_violating", "stop"):
        ctx = random_tick(rng, n, qd_now=False)
        objective = velocity_tracking(rng.normal(size=n))
        P = build(objective, providers, ctx)
        Q, _ = plan.build(objective, TickArrays.of(ctx))
        r_p = solve(P, solver, on_infeasible=policy)
        r_q = solve(Q, solver, on_infeasible=policy)
        assert r_p.status == r_q.status == "infeasible"
        assert r_q.violated == r_p.violated and any("relation" in v for v in r_q.violated)
        np.testing.assert_allclose(r_q.x, r_p.x, atol=1e-12)
        np.testing.assert_allclose(r_q.slack, r_p.slack, atol=1e-9)


class CustomRows:
    """A constraint kind the plan does not know."""

    slackable = True
    name = "custom"

    def rows(self, ctx):
        return Constraint(ctx.J_p[:1], np.array([0.05]), ("custom",))


class SlowSpeed(CartesianSpeed):
    """A subclass may change the rows: it is not the kind the plan knows."""

    def rows(self, ctx):
        c = super().rows(ctx)
        return Constraint(c.G, 0.5 * c.h, c.labels)


def test_unknown_kinds_get_no_plan_and_the_servo_builds_through_the_providers():
    assert compile_plan([CustomRows()], n=3, sides=SIDES, image_size=SIZE) is None
    assert compile_plan([SlowSpeed(0.1)], n=3, sides=SIDES, image_size=SIZE) is None
    sc = kinsim.make_scene(0)
    Mt = {s: sc.cams[s].M for s in SIDES}
    settings = ControllerSettings(hold_orientation=False)
    planned = StereoServo(PointMassModel(), Mt["left"], Mt["right"], settings)
    custom = StereoServo(PointMassModel(), Mt["left"], Mt["right"], settings)
    custom._static.append(CustomRows())
    y = {s: project(Mt[s], sc.p0) for s in SIDES}
    y_hole = {s: project(Mt[s], sc.hole) for s in SIDES}
    goal = Goal({s: project(Mt[s], sc.approach) for s in SIDES})
    q = sc.p0
    qd_a, rec_a = planned.tick(q, y, y_hole, goal, 1 / 30)
    qd_b, rec_b = custom.tick(q, y, y_hole, goal, 1 / 30)
    assert planned._plan_cache[2] is not None and custom._plan_cache[2] is None
    assert custom.last_problem.labels[-1] == "custom"
    assert custom.last_problem.G[-1] @ qd_b <= 0.05 + 1e-9  # the custom row holds
    assert rec_a.status == rec_b.status == "optimal"
