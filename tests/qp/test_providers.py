"""Constraint providers against independent computations (finite differences of the
image-space barrier values along a motion, closed forms of the field-of-view rows)."""

import numpy as np

from qpservo.model.camera import depth, interaction, look_at, project
from qpservo.qp import FieldOfView, RelationBarrier, TickContext, View, ViewStack

SIDES = ("left", "right")


def ctx_for(Ms, p, hole, J_p):
    views = {}
    for s in SIDES:
        y = project(Ms[s], p)
        D = interaction(Ms[s], y)
        z = depth(Ms[s], p)
        views[s] = View(y, project(Ms[s], hole), D, z, D @ J_p / z)
    return TickContext(np.zeros(J_p.shape[1]), J_p, np.zeros((3, J_p.shape[1])), 0.1, views)


def test_relation_rows_are_minus_dh_dt_by_finite_difference():
    rng = np.random.default_rng(0)
    Ms = {
        s: look_at(np.array([-0.8, y, 0.6]), np.zeros(3), f_px=650).M
        for s, y in (("left", 0.2), ("right", -0.2))
    }
    hole = np.zeros(3)
    A = rng.normal(size=(5, 8))  # rows mixing both views
    b = rng.normal(size=5) * 50
    J_p = rng.normal(size=(3, 6))
    bar = RelationBarrier(A, b, gamma=1.0)
    for _ in range(5):
        p = rng.normal(scale=0.05, size=3)
        qd = rng.normal(size=6)
        c = ctx_for(Ms, p, hole, J_p)
        r = bar.rows(c)
        eps = 1e-6

        def h(pp):
            s8 = np.concatenate([np.r_[project(Ms[s], pp), project(Ms[s], hole)] for s in SIDES])
            return b - A @ s8

        dh = (h(p + eps * J_p @ qd) - h(p - eps * J_p @ qd)) / (2 * eps)
        np.testing.assert_allclose(r.G @ qd, -dh, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(r.h, h(p), rtol=1e-9)


def test_field_of_view_rows_closed_form():
    B = np.array([[2.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    v = View(np.array([600.0, 30.0]), np.zeros(2), np.zeros((2, 3)), 1.0, B)
    c = TickContext(np.zeros(3), np.eye(3), np.zeros((3, 3)), 0.1, {"left": v}, (640, 480))
    r = FieldOfView(margin_px=20, gamma=2.0).rows(c)
    np.testing.assert_allclose(r.h, 2.0 * np.array([580, 20, 10, 430]))
    np.testing.assert_allclose(r.G, [[-2, 0, 0], [2, 0, 0], [0, -3, 0], [0, 3, 0]])
    assert r.labels[1] == "fov/left/u_max"


def test_stacked_views_equal_the_per_view_context():
    """A context made from ``{side: View}`` and one from a ``ViewStack`` give the same rows,
    views and relation variables (the general column fill and the stacked fast path)."""
    rng = np.random.default_rng(3)
    Ms = {
        s: look_at(np.array([-0.8, y, 0.6]), np.zeros(3), f_px=650).M
        for s, y in (("left", 0.2), ("right", -0.2))
    }
    J_p = rng.normal(size=(3, 6))
    c = ctx_for(Ms, rng.normal(scale=0.05, size=3), np.zeros(3), J_p)
    v = c.views
    stacked = TickContext(
        c.q, c.J_p, c.J_w, c.dt, ViewStack(v.sides, v.y_peg, v.y_hole, v.D, v.depth, v.B)
    )
    assert tuple(stacked.views) == SIDES and "left" in stacked.views and "top" not in stacked.views
    s8 = np.zeros(8)
    for i, s in enumerate(SIDES):
        s8[4 * i : 4 * i + 4] = np.r_[c.views[s].y_peg, c.views[s].y_hole]
        np.testing.assert_array_equal(stacked.views[s].B, c.views[s].B)
    np.testing.assert_array_equal(stacked.s_vector(), s8)
    right_only = TickContext(c.q, c.J_p, c.J_w, c.dt, {"right": c.views["right"]})
    np.testing.assert_array_equal(right_only.s_vector(), np.r_[np.zeros(4), s8[4:]])
    A, b = rng.normal(size=(4, 8)), rng.normal(size=4)
    for prov in (RelationBarrier(A, b, gamma=2.0), FieldOfView(margin_px=20, gamma=2.0)):
        r1, r2 = prov.rows(c), prov.rows(stacked)
        np.testing.assert_array_equal(r1.G, r2.G)
        np.testing.assert_array_equal(r1.h, r2.h)
