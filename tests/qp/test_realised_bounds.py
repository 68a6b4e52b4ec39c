"""The speed rows bound the realised Cartesian speed (any direction), and the field of view
stays hard when the relations are infeasible."""

import numpy as np
import pytest
from scipy.optimize import linprog

from qpservo.qp import (
    CartesianSpeed,
    FieldOfView,
    TickContext,
    build,
    make_solver,
    solve,
    velocity_tracking,
)
from qpservo.qp.cartesian_speed import NORMALS as _N
from qpservo.qp.cartesian_speed import circumradius
from qpservo.qp.types import Constraint, ViewStack


def test_circumradius_of_the_cube_is_sqrt3():
    axes = np.vstack([np.eye(3), -np.eye(3)])
    assert circumradius(axes) == pytest.approx(np.sqrt(3.0))


def test_no_direction_exceeds_the_speed_bound_and_every_direction_gets_most_of_it():
    v_max = 0.1
    h = CartesianSpeed(v_max).rows(TickContext(np.zeros(3), np.eye(3), None, 1 / 30)).h
    rng = np.random.default_rng(0)
    best = []
    for _ in range(200):  # an LP, independent of the vertex enumeration
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        res = linprog(-d, A_ub=_N, b_ub=h, bounds=[(None, None)] * 3)
        best.append(-res.fun)
    assert max(best) <= v_max * (1 + 1e-6)
    assert min(best) >= 0.88 * v_max


class Unsatisfiable:
    """A relation-like row the FOV cannot allow: push the peg 10000 px up, every tick."""

    slackable = True
    name = "relation"

    def rows(self, ctx):
        G = -ctx.peg_jacobian[1:2] * 1.0  # -v_dot <= -big  <=>  v_dot >= big
        return Constraint(G, np.array([-1e4]), ("relation[0]",))


def test_an_infeasible_relation_gives_way_but_the_field_of_view_does_not():
    rng = np.random.default_rng(2)
    n = 6
    J = rng.normal(size=(3, n))
    B = rng.normal(size=(2, n)) * 300.0  # one view's image Jacobian [px/rad]
    y = np.array([[160.0, 25.0]])  # 5 px inside the 20 px margin's edge at the top
    views = ViewStack(("left",), y, y, np.zeros((1, 2, 3)), np.ones(1), B)
    ctx = TickContext(np.zeros(n), J, None, 1 / 30, views, (320, 240))
    fov = FieldOfView(margin_px=20.0, gamma=2.0)
    P = build(velocity_tracking(np.zeros(n)), [Unsatisfiable(), fov], ctx)
    r = solve(P, make_solver("daqp"), on_infeasible="least_violating")
    assert r.status == "infeasible" and r.violated == ("relation[0]",)
    G, h, _ = fov.rows(ctx)
    assert np.all(G @ r.x <= h + 1e-6)  # the peg is not pushed out of the image
