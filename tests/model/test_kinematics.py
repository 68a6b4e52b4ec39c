"""qpservo.model.kinematics against an independent closed-form DH product and finite differences."""

from pathlib import Path

import numpy as np
import pytest

from qpservo.model.kinematics import RobotModel

URDF = Path(__file__).resolve().parents[2] / "sim" / "assets" / "ur3e.urdf"

# Universal Robots' published UR3e DH table (not read from the URDF on purpose).
DH_D = [0.15185, 0.0, 0.0, 0.13105, 0.08535, 0.0921]
DH_A = [0.0, -0.24355, -0.2132, 0.0, 0.0, 0.0]
DH_ALPHA = [np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0]


def dh_fk(q):
    """Standard DH: T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)."""
    T = np.eye(4)
    for th, d, a, al in zip(q, DH_D, DH_A, DH_ALPHA, strict=True):
        ct, st, ca, sa = np.cos(th), np.sin(th), np.cos(al), np.sin(al)
        T = T @ np.array(
            [
                [ct, -st * ca, st * sa, a * ct],
                [st, ct * ca, -ct * sa, a * st],
                [0.0, sa, ca, d],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
    return T


@pytest.fixture(scope="module")
def model():
    return RobotModel.from_urdf(URDF, point_offset=(0.01, -0.02, 0.17))


def test_limits_and_dof(model):
    assert model.dof == 6
    np.testing.assert_allclose(model.q_max, [2 * np.pi, 2 * np.pi, np.pi] + [2 * np.pi] * 3)
    np.testing.assert_allclose(model.q_min, -model.q_max)
    np.testing.assert_allclose(model.qd_max, [np.pi] * 3 + [2 * np.pi] * 3)


def test_flange_pose_matches_dh_product(model):
    rng = np.random.default_rng(0)
    for _ in range(200):
        q = rng.uniform(-np.pi, np.pi, 6)
        np.testing.assert_allclose(model.flange_pose(q), dh_fk(q), atol=1e-12)


def test_zero_configuration_is_urs():
    # At q = 0 the UR arm is stretched along -x of the base: x = a2 + a3, y = -(d4 + d6),
    # z = d1 - d5, flange z axis pointing along -y.
    T = RobotModel.from_urdf(URDF).flange_pose(np.zeros(6))
    np.testing.assert_allclose(T[:3, 3], [-0.24355 - 0.2132, -0.13105 - 0.0921, 0.15185 - 0.08535])
    np.testing.assert_allclose(T[:3, 2], [0, -1, 0], atol=1e-15)


def test_point_is_offset_in_tip_frame(model):
    q = np.array([0.3, -1.2, 1.1, -1.4, -1.5, 0.2])
    T = dh_fk(q)
    np.testing.assert_allclose(
        model.point(q), T[:3, :3] @ [0.01, -0.02, 0.17] + T[:3, 3], atol=1e-12
    )


def test_point_jacobian_matches_finite_difference(model):
    rng = np.random.default_rng(1)
    h = 1e-6
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 6)
        J = model.point_jacobian(q)
        Jfd = np.column_stack(
            [(model.point(q + h * e) - model.point(q - h * e)) / (2 * h) for e in np.eye(6)]
        )
        np.testing.assert_allclose(J, Jfd, atol=1e-8)


def test_frame_jacobian_matches_finite_difference(model):
    rng = np.random.default_rng(2)
    h = 1e-6
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 6)
        J = model.frame_jacobian(q)
        cols = []
        for e in np.eye(6):
            Tp, Tm = dh_fk(q + h * e), dh_fk(q - h * e)
            v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ dh_fk(q)[:3, :3].T  # skew(w)
            cols.append(np.r_[v, dR[2, 1], dR[0, 2], dR[1, 0]])
        np.testing.assert_allclose(J, np.column_stack(cols), atol=1e-8)


def test_bad_input_is_a_clear_error(model):
    with pytest.raises(ValueError, match="shape"):
        model.point(np.zeros(5))
    with pytest.raises(ValueError, match="tip frame"):
        RobotModel.from_urdf(URDF, tip_frame="nope")
    with pytest.raises(FileNotFoundError):
        RobotModel.from_urdf("missing.urdf")


def test_one_pass_kinematics_equals_the_separate_calls(model):
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 6)
        k = model.kinematics(q)
        np.testing.assert_allclose(k.p, model.point(q), atol=1e-14)
        np.testing.assert_allclose(k.J_p, model.point_jacobian(q), atol=1e-14)
        np.testing.assert_allclose(k.J_w, model.frame_jacobian(q)[3:], atol=1e-14)
        # the tracked point follows the offset of a copy made for another point
        other = model.with_point_offset((0.0, 0.0, 0.1))
        np.testing.assert_allclose(other.kinematics(q).p, other.point(q), atol=1e-14)
