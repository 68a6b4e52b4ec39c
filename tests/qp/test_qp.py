"""The per-tick QP: hard rows hold on random problems; infeasibility is reported."""

import numpy as np
import pytest

from qpservo.qp import (
    Bounds,
    CartesianSpeed,
    Constraint,
    Equality,
    JointVelocityLimit,
    OrientationHold,
    TickContext,
    build,
    make_solver,
    solve,
    velocity_tracking,
)
from qpservo.qp.solvers import QpsolversSolver

pytestmark = pytest.mark.filterwarnings("ignore")

SOLVERS = ["daqp", "quadprog", "osqp"] + [
    f"qpsolvers:{n}" for n in ("daqp", "osqp", "proxqp", "clarabel", "piqp", "quadprog")
]


class RandomRows:
    slackable = True
    name = "random"

    def __init__(self, G, h):
        self.G, self.h = G, h

    def rows(self, ctx):
        return Constraint(self.G, self.h)


def random_problem(rng, n=6, m=24):
    q = rng.uniform(-1, 1, size=n)
    J = rng.normal(size=(6, n))
    ctx = TickContext(q, J[:3], J[3:], 1 / 30)
    G = rng.normal(size=(m, n)) * rng.uniform(0.01, 100, size=(m, 1))  # badly scaled rows
    x_feas = rng.normal(scale=0.1, size=n)
    # feasible by construction: h >= G x_feas where x_feas also satisfies J_w x = 0
    N = np.linalg.svd(J[3:])[2][3:].T  # null space of J_w
    x_feas = N @ rng.normal(scale=0.05, size=N.shape[1])
    h = G @ x_feas + rng.uniform(0, 1, size=m) * np.abs(G).sum(axis=1) * 0.01
    providers = [
        RandomRows(G, h),
        JointVelocityLimit(np.full(n, 1.0)),
        CartesianSpeed(0.5),
        OrientationHold(),
    ]
    qd_nom = rng.normal(scale=3.0, size=n)
    return build(velocity_tracking(qd_nom), providers, ctx)


@pytest.mark.parametrize("solver", SOLVERS)
def test_random_problems_never_violate_hard_rows(solver):
    name = solver.split(":")[-1]
    try:
        s = make_solver(solver)
    except ValueError:
        pytest.skip(f"{name} not installed")
    rng = np.random.default_rng(0)
    for _ in range(30):
        P = random_problem(rng)
        r = solve(P, s)
        if r.status == "optimal":
            assert P.max_violation(r.x) <= 1e-6
        else:
            # an inaccurate solve is reported, never passed as optimal
            assert r.status in ("infeasible", "failed")


def test_daqp_solution_is_optimal_against_clarabel():
    rng = np.random.default_rng(1)
    ref = QpsolversSolver("clarabel")
    for _ in range(10):
        P = random_problem(rng)
        a = solve(P, make_solver("daqp"))
        b = solve(P, ref)
        assert a.status == b.status == "optimal"
        np.testing.assert_allclose(a.x, b.x, atol=1e-5)


class Fixed:
    def __init__(self, r, slackable=True, name="fixed"):
        self.r, self.slackable, self.name = r, slackable, name

    def rows(self, ctx):
        return self.r


def test_infeasible_tick_is_reported_with_rows():
    n = 3
    ctx = TickContext(np.zeros(n), np.eye(3), np.zeros((3, 3)), 0.1)
    # x0 <= -1 and -x0 <= -1 (x0 >= 1): contradictory
    rows = Constraint(np.array([[1.0, 0, 0], [-1.0, 0, 0]]), np.array([-1.0, -1.0]), ("a", "b"))
    P = build(velocity_tracking(np.zeros(n)), [Fixed(rows)], ctx)
    for policy in ("least_violating", "stop"):
        r = solve(P, make_solver("daqp"), on_infeasible=policy)
        assert r.status == "infeasible"
        assert r.slack.max() > 0.5
        assert set(r.violated) & {"a", "b"}
        if policy == "stop":
            np.testing.assert_array_equal(r.x, 0.0)
        else:
            assert abs(r.x[0]) < 1e-3  # least violating: split the difference


def test_conflicting_hard_rows_fail_loudly():
    n = 2
    ctx = TickContext(np.zeros(n), np.zeros((3, n)), np.zeros((3, n)), 0.1)
    provs = [
        Fixed(Bounds(np.array([1.0, -1]), np.array([2.0, 1])), slackable=False),
        Fixed(Equality(np.array([[1.0, 0.0]]), np.array([0.0])), slackable=False),
    ]
    P = build(velocity_tracking(np.zeros(n)), provs, ctx)
    r = solve(P, make_solver("daqp"))
    assert r.status == "failed"
    np.testing.assert_array_equal(r.x, 0.0)


def test_unknown_solver_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown QP solver"):
        make_solver("gurobi")
    with pytest.raises(ValueError, match="not installed"):
        make_solver("qpsolvers:nonexistent")


def test_stacked_rows_are_the_problem_and_give_the_same_solution():
    """``build`` keeps ``lower <= [I; G; A] x <= upper``; daqp on that stacked form and on the
    separate arrays agree, and the stacked residual equals the row-by-row violation."""
    from qpservo.qp.problem import NO_LOWER
    from qpservo.qp.solve import _hard_violation, _residual

    rng = np.random.default_rng(4)
    daqp = make_solver("daqp")
    for _ in range(5):
        P = random_problem(rng)
        n, m, k = P.n, P.G.shape[0], P.A.shape[0]
        np.testing.assert_array_equal(P.C, np.vstack([np.eye(n), P.G, P.A]))
        np.testing.assert_array_equal(P.upper, np.r_[P.ub, P.h, P.b])
        np.testing.assert_array_equal(P.lower, np.r_[P.lb, np.full(m, NO_LOWER), P.b])
        x1, _ = daqp.solve(P.H, P.c, P.G.copy(), P.h.copy(), P.A.copy(), P.b.copy(), P.lb, P.ub)
        x2, _ = daqp.solve_stacked(P.H, P.c, P.C[n:], P.upper, P.lower, n_eq=k)
        np.testing.assert_array_equal(x1, x2)
        x = rng.normal(size=n)  # any point, feasible or not
        r, v = _residual(P, x)
        np.testing.assert_allclose(r, P.G @ x - P.h, atol=1e-12)
        assert v == pytest.approx(_hard_violation(P, x, P.G @ x - P.h), abs=1e-12)
