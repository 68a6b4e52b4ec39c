"""The least-violating fallback keeps the hard rows (speed, joint limits, holds): on a real
infeasible eye-in-hand QP, and by construction when the fallback's solver is inaccurate."""

from __future__ import annotations

import numpy as np
import pytest

from qpservo.control.eye_in_hand import EyeInHandServo, FreeCamera, MomentGoal, RegionObservation
from qpservo.qp import (
    CartesianSpeed,
    Constraint,
    JointVelocityLimit,
    TickContext,
    build,
    make_solver,
    solve,
    velocity_tracking,
)
from qpservo.qp.types import Equality
from qpservo.settings.eye_in_hand import EyeInHandSettings
from qpservo.task.port import PortSpec
from qpservo.testing import eye_in_hand_kinsim as ks
from qpservo.testing.planar_projector import PlanarTarget

DT = 1 / 30
V_MAX = 0.10


def _square(half: float) -> np.ndarray:
    """(4, 2) a square of half side ``half`` [normalised] about the optical axis."""
    return np.array([[-half, -half], [half, -half], [half, half], [-half, half]])


def test_a_region_wider_than_the_image_is_infeasible_and_the_command_keeps_the_speed():
    """The region's points lie outside the image on every side: the region-in-image
    barrier asks the camera to back off faster than the speed bound allows. The tick is
    infeasible (reported), and the least-violating command keeps ||v|| <= v_max and the
    joint speed bounds."""
    target = PlanarTarget(tuple(PortSpec().region_contours()), np.eye(4))
    goal = MomentGoal(target.moments(ks.desired_pose(0.15)), 0.15)
    s = EyeInHandSettings(max_speed_m_s=V_MAX, on_infeasible="least_violating")
    cam = FreeCamera(max_twist=1.0)
    servo = EyeInHandServo(cam, ks.K_DEFAULT, ks.SIZE_DEFAULT, s)
    obs = RegionObservation.from_contours([_square(1.6)], plane=(0.0, 0.0, 1 / 0.15))
    qd, rec = servo.tick(np.zeros(6), obs, goal, DT)
    assert rec.status == "infeasible"
    assert any(v.startswith("region_fov") for v in rec.violated)
    assert np.linalg.norm(rec.v_cmd[:3]) <= V_MAX * (1 + 1e-6)
    assert np.linalg.norm(rec.v_cmd[:3]) > 0.5 * V_MAX  # it does back off, at the bound
    assert np.all(np.abs(qd) <= cam.qd_max + 1e-9)


class _Task:
    """A slackable row asking for a speed of 2 v_max along +x (what a barrier may ask)."""

    slackable = True
    name = "task"

    def rows(self, ctx):
        return Constraint(np.array([[-1.0, 0.0, 0.0]]), np.array([-2.0 * V_MAX]), ("task",))


class _Sloppy:
    """daqp, whose least-violating solution (the call over more variables than ``n``)
    comes back with its command 5x too large: an inaccurate fallback solver."""

    def __init__(self, n: int) -> None:
        self.n, self.inner = n, make_solver("daqp")

    def solve(self, H, c, G, h, A, b, lb, ub):
        x, st = self.inner.solve(H, c, G, h, A, b, lb, ub)
        if x is not None and H.shape[0] > self.n:
            x = x.copy()
            x[: self.n] *= 5.0
        return x, st


def _problem(extra=()):
    ctx = TickContext(np.zeros(3), np.eye(3), None, DT)
    objective = velocity_tracking(np.array([0.3, 0.0, 0.0]), weight=np.eye(3))
    providers = [CartesianSpeed(V_MAX), JointVelocityLimit(np.full(3, 0.5)), _Task(), *extra]
    return build(objective, providers, ctx)


def test_an_inaccurate_fallback_is_scaled_into_the_hard_rows():
    """The sloppy solver's least-violating command is 5x over the speed bound; what the
    tick returns keeps every speed row (and says it scaled), where the raw one does not."""
    P = _problem()
    raw = _Sloppy(3).solve(*_least_violating_arrays(P))[0][:3]
    assert np.linalg.norm(raw) > 2 * V_MAX  # the raw command breaks the bound
    r = solve(P, _Sloppy(3), on_infeasible="least_violating")
    assert r.status == "infeasible"
    assert "scaled" in r.solver_status
    speed = P.G[~P.slackable] @ r.x - P.h[~P.slackable]
    assert speed.max() <= 1e-9
    assert np.linalg.norm(r.x) <= V_MAX * (1 + 1e-9)
    assert r.x[0] == pytest.approx(raw[0] * r.x[0] / raw[0])  # the same direction
    assert np.allclose(np.cross(r.x, raw), 0.0, atol=1e-12)


class _Offset:
    """A hard equality x_2 = 0.01 (a hold that zero does not keep)."""

    slackable = False
    name = "offset"

    def rows(self, ctx):
        return Equality(np.array([[0.0, 0.0, 1.0]]), np.array([0.01]), ("offset",))


def test_a_fallback_no_scaling_can_repair_fails_to_zero():
    """A hard equality the sloppy command misses and zero misses too: no scaling keeps it,
    so the tick fails with a zero command (never a command past a hard row)."""
    P = _problem([_Offset()])
    r = solve(P, _Sloppy(3), on_infeasible="least_violating")
    assert r.status == "failed"
    assert np.all(r.x == 0.0)


def _least_violating_arrays(P):
    """The fallback's arrays as ``solve`` builds them (for the raw command)."""
    n, m = P.n, P.G.shape[0]
    idx = np.flatnonzero(P.slackable)
    ns = idx.shape[0]
    H2 = np.zeros((n + ns, n + ns))
    H2[:n, :n] = P.H
    H2[n:, n:] = 1e6 * np.eye(ns)
    G2 = np.zeros((m, n + ns))
    G2[:, :n] = P.G
    G2[idx, n + np.arange(ns)] = -1.0
    A2 = np.hstack([P.A, np.zeros((P.A.shape[0], ns))])
    lb2 = np.concatenate([P.lb, np.zeros(ns)])
    ub2 = np.concatenate([P.ub, np.full(ns, 1e20)])
    return H2, np.concatenate([P.c, np.zeros(ns)]), G2, P.h, A2, P.b, lb2, ub2
