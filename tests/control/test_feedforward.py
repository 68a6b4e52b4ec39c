"""The insertion's feed-forward turned so that the servoed u rows do not see it: against the
line where both views' u stay constant (the cross product of the two u rows, an independent
formulation), finite differences of the true projections, and a UR3e servo tick."""

from pathlib import Path

import numpy as np
import pytest

from qpservo.control.feedforward import image_neutral
from qpservo.control.goal import Goal
from qpservo.control.servo import StereoServo
from qpservo.model.camera import interaction, project
from qpservo.settings.controller import ControllerSettings
from qpservo.testing import ur3e_loop

URDF = Path(__file__).resolve().parents[2] / "sim" / "assets" / "ur3e.urdf"
SIDES = ("left", "right")
FF = np.array([0.0, 0.0, -0.02])  # 20 mm/s down [m/s]


def _u_rows(Mt, p):
    """du/dp (2, 3) [px/m] of both views at the point p (3,)."""
    rows = []
    for k in SIDES:
        y = project(Mt[k], p)
        z = Mt[k][2] @ np.r_[p, 1.0]
        rows.append(interaction(Mt[k], y)[0] / z)
    return np.array(rows)


@pytest.mark.skipif(not URDF.is_file(), reason="sim/assets/ur3e.urdf not in the tree")
def test_turned_feedforward_follows_the_line_where_both_u_stay_put():
    _, _, hole, Mt, _ = ur3e_loop.scene(URDF, seed=5)
    p = hole + np.array([0.03, -0.02, 0.03])  # off the symmetric cameras' vertical u-line
    J = _u_rows(Mt, p)
    ff = image_neutral(FF, J, max_tilt_rad=0.2)
    np.testing.assert_allclose(J @ ff, 0.0, atol=1e-9 * np.abs(J).max())
    assert ff @ FF == pytest.approx(FF @ FF)  # the turn is normal to the feed-forward
    line = np.cross(J[0], J[1])  # the u-line's direction, formed independently
    line *= np.sign(line @ FF) / np.linalg.norm(line)
    np.testing.assert_allclose(ff / np.linalg.norm(ff), line, atol=1e-9)
    assert np.degrees(np.arccos(line @ FF / 0.02)) > 0.1  # the axis itself is not neutral
    # finite differences of the true projections: u does not move along it, it does down
    # the axis
    h = 0.05  # [s]
    du = [project(Mt[k], p + h * ff)[0] - project(Mt[k], p)[0] for k in SIDES]
    du_axis = [project(Mt[k], p + h * FF)[0] - project(Mt[k], p)[0] for k in SIDES]
    assert np.abs(du).max() < 1e-3 < np.abs(du_axis).max()


def test_turn_is_bounded_and_trivial_cases_are_unchanged():
    J = np.array([[900.0, -360.0, 50.0], [900.0, 350.0, 40.0]])  # [px/m], a 3-4 deg u-line
    free = image_neutral(FF, J, max_tilt_rad=0.5)
    tilt = np.arctan(np.linalg.norm(free - FF) / 0.02)
    assert np.degrees(tilt) > 2.0
    bounded = image_neutral(FF, J, max_tilt_rad=0.01)
    assert np.linalg.norm(bounded - FF) == pytest.approx(np.tan(0.01) * 0.02)
    np.testing.assert_allclose(
        (bounded - FF) / np.linalg.norm(bounded - FF), (free - FF) / np.linalg.norm(free - FF)
    )
    np.testing.assert_array_equal(image_neutral(FF, np.zeros((0, 3)), max_tilt_rad=0.1), FF)
    np.testing.assert_array_equal(image_neutral(np.zeros(3), J, max_tilt_rad=0.1), 0.0)
    with pytest.raises(ValueError, match="max_tilt_rad"):
        image_neutral(FF, J, max_tilt_rad=-0.1)


@pytest.mark.skipif(not URDF.is_file(), reason="sim/assets/ur3e.urdf not in the tree")
@pytest.mark.parametrize("tilt_max", [0.0, 0.1])
def test_insertion_tick_descends_without_moving_the_servoed_u(tilt_max):
    true_model, model, hole, Mt, _ = ur3e_loop.scene(URDF, seed=5)
    q = ur3e_loop.Q0.copy()
    s = ControllerSettings(
        law="calibrated", insertion_feedforward_tilt_max_rad=tilt_max, yaw_servo=False
    )
    servo = StereoServo(model, Mt["left"], Mt["right"], s, M_true=Mt)
    p = model.point(q)
    y = {k: project(Mt[k], p) for k in SIDES}
    yh = {k: project(Mt[k], hole) for k in SIDES}
    goal = Goal(
        {k: y[k].copy() for k in SIDES},  # on the u-line already: no error to servo
        mask={k: np.array([1.0, 0.0]) for k in SIDES},
        feedforward_m_s=FF,
    )
    qd, rec = servo.tick(q, y, yh, goal, 1 / 30)
    assert rec.status == "optimal"
    h = 1e-4
    p_dot = (model.point(q + h * qd) - p) / h
    assert p_dot @ FF / 0.02 == pytest.approx(0.02, rel=0.02)  # the descent goes on
    du = np.abs(_u_rows(Mt, p) @ p_dot)  # [px/s]
    if tilt_max > 0:
        assert du.max() < 0.05
    else:
        assert du.max() > 0.2  # along the axis both u drift: the servo would lag behind


@pytest.mark.skipif(not URDF.is_file(), reason="sim/assets/ur3e.urdf not in the tree")
@pytest.mark.parametrize("neutral", [False, True])
def test_frozen_u_keeps_the_descent_on_the_u_line_through_the_goals_neutral_rows(neutral):
    true_model, model, hole, Mt, _ = ur3e_loop.scene(URDF, seed=5)
    q = ur3e_loop.Q0.copy()
    s = ControllerSettings(law="calibrated", yaw_servo=False)
    servo = StereoServo(model, Mt["left"], Mt["right"], s, M_true=Mt)
    p = model.point(q)
    y = {k: project(Mt[k], p) for k in SIDES}
    yh = {k: project(Mt[k], hole) for k in SIDES}
    goal = Goal(
        {k: y[k] + np.array([2.0, 0.0]) for k in SIDES},  # an error the zero mask ignores
        mask={k: np.zeros(2) for k in SIDES},
        feedforward_m_s=FF,
        neutral={k: np.array([1.0, 0.0]) for k in SIDES} if neutral else None,
    )
    qd, rec = servo.tick(q, y, yh, goal, 1 / 30)
    p_dot = (model.point(q + 1e-4 * qd) - p) / 1e-4
    du = np.abs(_u_rows(Mt, p) @ p_dot)
    assert (du.max() < 0.05) if neutral else (du.max() > 0.2)


def _pinv_reference(ff, J, max_tilt_rad):
    """The turn by the SVD pseudo-inverse in the plane's projector (the first formulation)."""
    n = np.linalg.norm(ff)
    a = ff / n
    P = np.eye(3) - np.outer(a, a)
    d = P @ (-np.linalg.pinv(J @ P, rcond=1e-9) @ (J @ ff))
    limit = np.tan(max_tilt_rad) * n
    if np.linalg.norm(d) > limit:
        d *= limit / np.linalg.norm(d)
    return ff + d


@pytest.mark.parametrize("rows", [1, 2, 3, 4])
def test_the_closed_form_equals_the_pseudo_inverse(rows):
    """Random feed-forwards and servoed rows (well conditioned, nearly dependent and exactly
    dependent columns in the plane): the closed form (or its fallback) against pinv."""
    rng = np.random.default_rng(rows)
    for k in range(200):
        ff = rng.normal(size=3) * rng.uniform(0.001, 0.05)
        if k % 5 == 0:
            ff = np.array([0.0, 0.0, -0.02]) if k % 2 else np.array([0.01, 0.0, 0.0])
        J = rng.normal(scale=800, size=(rows, 3))
        if k % 7 == 0 and rows > 1:  # rows dependent in the plane normal to ff
            J[1:] = J[0] * rng.normal(size=(rows - 1, 1))
            if k % 2:  # nearly: a small part of any direction
                J[1:] += rng.normal(scale=800, size=(rows - 1, 3)) * 10.0 ** -rng.uniform(0, 12)
        tilt = 0.05 if k % 3 else 1.2
        got = image_neutral(ff, J, max_tilt_rad=tilt)
        ref = _pinv_reference(ff, J, tilt)
        assert abs((got - ff) @ ff) <= 1e-12 * (ff @ ff)  # normal to ff
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * np.linalg.norm(ff) + 1e-18)
