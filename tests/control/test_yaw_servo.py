"""The yaw servo's row: the commanded joint velocity turns the tool about the hole's axis
at the law's rate and holds the other two rotations, checked against finite differences of
the UR3e's forward kinematics (Pinocchio), with the peg point's translation still servoed."""

from pathlib import Path

import numpy as np
import pytest

from qpservo.control import laws
from qpservo.control.goal import Goal
from qpservo.control.servo import StereoServo
from qpservo.model.camera import project
from qpservo.qp import OrientationHold
from qpservo.qp.yaw_rate import YawRate
from qpservo.settings.controller import ControllerSettings
from qpservo.testing import ur3e_loop

kinematics = pytest.importorskip("qpservo.model.kinematics")
URDF = Path(__file__).resolve().parents[2] / "sim" / "assets" / "ur3e.urdf"
SIDES = ("left", "right")
pytestmark = pytest.mark.skipif(not URDF.is_file(), reason="sim/assets/ur3e.urdf not in the tree")


def _rotation_vector(R: np.ndarray) -> np.ndarray:
    """so(3) log of a small rotation (3,) [rad]."""
    a = np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return w * (0.5 if a < 1e-9 else a / (2 * np.sin(a)))


def test_yaw_rate_is_minus_gain_times_yaw_clipped():
    assert laws.yaw_rate(0.01, gain=1.5, max_rate_rad_s=0.1) == pytest.approx(-0.015)
    assert laws.yaw_rate(-0.01, gain=1.5, max_rate_rad_s=0.1) == pytest.approx(0.015)
    assert laws.yaw_rate(1.0, gain=1.5, max_rate_rad_s=0.1) == pytest.approx(-0.1)


def test_yaw_rate_row_rejects_a_zero_axis():
    with pytest.raises(ValueError, match="non-zero"):
        YawRate(np.zeros(3), 0.1)


@pytest.mark.parametrize("yaw_deg", [-2.0, 1.0])
def test_tick_turns_the_tool_about_the_hole_axis_at_the_law_rate(yaw_deg):
    true_model, model, hole, Mt, nominal = ur3e_loop.scene(URDF, seed=5)
    q = ur3e_loop.Q0.copy()
    s = ControllerSettings(yaw_gain=1.5, yaw_rate_max_rad_s=0.1)
    servo = StereoServo(model, Mt["left"], Mt["right"], s)
    p = true_model.point(q)
    y = {k: project(Mt[k], p) for k in SIDES}
    yh = {k: project(Mt[k], hole) for k in SIDES}
    target = {k: y[k] + np.array([3.0, -2.0]) for k in SIDES}  # a translation to servo too
    yaw = np.radians(yaw_deg)
    qd, rec = servo.tick(q, y, yh, Goal(target, yaw_rad=yaw), 1 / 30)
    assert rec.status == "optimal"
    rate = -1.5 * yaw
    assert rec.yaw_rate_rad_s == pytest.approx(rate) and rec.yaw_rad == yaw
    up = -np.asarray(s.insertion_axis, float)
    prob = servo.last_problem
    k = prob.eq_labels.index("w_x")
    np.testing.assert_allclose(prob.b[k : k + 3], rate * up)  # the hold's row now turns
    # finite differences of the forward kinematics: the tool's rotation over a short step
    h = 1e-4
    R0 = model.flange_pose(q)[:3, :3]
    R1 = model.flange_pose(q + h * qd)[:3, :3]
    w = _rotation_vector(R1 @ R0.T) / h  # world-frame angular velocity [rad/s]
    np.testing.assert_allclose(w, rate * up, atol=2e-4)
    # the peg point still moves (the translation servo is not given up for the yaw)
    p_dot = (model.point(q + h * qd) - model.point(q)) / h
    assert np.linalg.norm(p_dot) > 1e-3


def test_no_yaw_measured_or_held_keeps_the_orientation():
    _, model, hole, Mt, _ = ur3e_loop.scene(URDF, seed=5)
    q = ur3e_loop.Q0.copy()
    servo = StereoServo(model, Mt["left"], Mt["right"], ControllerSettings())
    p = model.point(q)
    y = {k: project(Mt[k], p) for k in SIDES}
    yh = {k: project(Mt[k], hole) for k in SIDES}
    target = {k: y[k] + np.array([3.0, -2.0]) for k in SIDES}
    for goal in (Goal(target), Goal(target, yaw_rad=0.02, hold_yaw=True)):
        qd, rec = servo.tick(q, y, yh, goal, 1 / 30)
        J = model.frame_jacobian(q)
        np.testing.assert_allclose(J[3:] @ qd, 0.0, atol=1e-9)
        assert rec.yaw_rad is None and rec.yaw_rate_rad_s == 0.0
    assert any(isinstance(r, OrientationHold) for r in servo._static)
