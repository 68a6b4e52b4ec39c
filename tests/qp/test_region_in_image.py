"""Region-in-image rows: -dh/dt by finite differences of the exact projector, and the
barrier keeps the region in view when the nominal motion would push it out."""

from __future__ import annotations

import numpy as np

from qpservo.control.eye_in_hand import (
    EyeInHandServo,
    FreeCamera,
    MomentGoal,
    RegionObservation,
    extreme_points,
)
from qpservo.qp.camera_axis_hold import CameraAxisHold
from qpservo.qp.camera_context import CameraTickContext
from qpservo.qp.region_in_image import RegionInImage
from qpservo.settings.eye_in_hand import EyeInHandSettings
from qpservo.task.port import PortSpec
from qpservo.testing import eye_in_hand_kinsim as ks
from qpservo.testing.planar_projector import PlanarTarget, move_camera

K = ks.K_DEFAULT
TARGET = PlanarTarget(tuple(PortSpec().region_contours()), np.eye(4))


def _h(T, margin):
    """Distances of the 4 extreme points to the 4 borders (order of the rows) [px]."""
    pts = extreme_points(np.vstack(TARGET.image_contours(T)))
    out = []
    for x, y in pts:
        u, v = K[0, 0] * x + K[0, 2], K[1, 1] * y + K[1, 2]
        out += [u - margin, 639 - margin - u, v - margin, 479 - margin - v]
    return np.array(out)


def test_rows_are_minus_dh_dt_of_the_projected_region():
    T = ks.start_pose(5)
    pts = extreme_points(np.vstack(TARGET.image_contours(T)))
    A, B, C = TARGET.plane(T)
    depths = 1.0 / (A * pts[:, 0] + B * pts[:, 1] + C)
    ctx = CameraTickContext(
        np.zeros(6), np.eye(3), np.eye(3), 0.1, J_cam=np.eye(6),
        region_points=pts, region_depths=depths, K=K,
    )  # fmt: skip
    rows = RegionInImage(margin_px=5.0, gamma=1.0).rows(ctx)
    rng = np.random.default_rng(0)
    for _ in range(3):
        tw = rng.normal(size=6) * [0.05, 0.05, 0.05, 0.2, 0.2, 0.2]
        eps = 1e-6
        dh = (_h(move_camera(T, tw, eps), 5.0) - _h(move_camera(T, tw, -eps), 5.0)) / (2 * eps)
        # the extreme point is a vertex whose identity may switch; compare where it does not
        np.testing.assert_allclose(rows.G @ tw, -dh, atol=2e-2 * np.abs(dh).max())
    np.testing.assert_allclose(rows.h, _h(T, 5.0))


def test_barrier_keeps_the_region_in_view():
    """A goal seen far off-centre (region beyond the image edge): the servo stops at the
    border instead of losing the region."""
    T_des = ks.desired_pose(0.15)
    T_goal = T_des.copy()
    T_goal[0, 3] -= 0.14  # the port would be centred ~360 px right of the image centre
    goal = MomentGoal(TARGET.moments(T_goal), 0.15)
    s = EyeInHandSettings(fov_margin_px=10.0)
    servo = EyeInHandServo(FreeCamera(), K, ks.SIZE_DEFAULT, s)
    T = T_des.copy()
    for _ in range(200):
        obs = RegionObservation.from_contours(TARGET.image_contours(T), plane=TARGET.plane(T))
        v, rec = servo.tick(np.zeros(6), obs, goal, 1 / 30)
        T = move_camera(T, v, 1 / 30)
        assert _h(T, 10.0).min() > -0.5  # never more than half a pixel past the margin
    assert any(a.startswith("region_fov") for a in rec.active)


def test_axis_hold_rows():
    ctx = CameraTickContext(np.zeros(6), np.eye(3), np.eye(3), 0.1, J_cam=2 * np.eye(6))
    eq = CameraAxisHold(("w_z", "v_x")).rows(ctx)
    assert eq.labels == ("hold/w_z", "hold/v_x")
    np.testing.assert_allclose(eq.A, 2 * np.eye(6)[[5, 0]])
    assert CameraAxisHold(()).rows(ctx) is None
