"""Pinocchio (controller) and MuJoCo (world) read the same URDF and must agree exactly."""

import mujoco
import numpy as np
import pytest

from qpservo.model.kinematics import RobotModel
from sim.scene import JOINTS, URDF_PATH


@pytest.fixture(scope="module")
def pin_model():
    return RobotModel.from_urdf(URDF_PATH)


def _rot_err(R1, R2):
    """Rotation angle between R1 and R2 [rad] (chordal form: exact to ~1e-16 for small
    angles, unlike arccos of the trace)."""
    return float(2 * np.arcsin(min(1.0, np.linalg.norm(R1 - R2) / (2 * np.sqrt(2)))))


def _mujoco_check(model, data, qadr, vadr, body, pin_model, n, rng):
    jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    worst_p = worst_r = worst_j = 0.0
    for _ in range(n):
        q = rng.uniform(pin_model.q_min, pin_model.q_max)
        data.qpos[qadr] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        T = pin_model.flange_pose(q)
        worst_p = max(worst_p, np.abs(data.xpos[body] - T[:3, 3]).max())
        worst_r = max(worst_r, _rot_err(data.xmat[body].reshape(3, 3), T[:3, :3]))
        mujoco.mj_jacBody(model, data, jp, jr, body)
        J = np.vstack([jp, jr])[:, vadr]
        worst_j = max(worst_j, np.abs(J - pin_model.frame_jacobian(q)).max())
    return worst_p, worst_r, worst_j


def test_pinocchio_and_mujoco_urdf_import_agree_on_200_configurations(pin_model):
    model = mujoco.MjSpec.from_file(str(URDF_PATH)).compile()
    data = mujoco.MjData(model)
    qadr = [model.jnt_qposadr[model.joint(j).id] for j in JOINTS]
    vadr = [model.jnt_dofadr[model.joint(j).id] for j in JOINTS]
    p, r, j = _mujoco_check(
        model, data, qadr, vadr, model.body("tool0").id, pin_model, 200, np.random.default_rng(7)
    )
    assert p < 1e-9 and r < 1e-9 and j < 1e-8, (p, r, j)


def test_the_full_world_keeps_the_urdf_kinematics(pin_model):
    from sim.world import open_world

    w = open_world("tasks/cylinder.yaml", trial=1, randomize=False)
    p, r, j = _mujoco_check(
        w.model,
        mujoco.MjData(w.model),
        w.ids.qadr,
        w.ids.vadr,
        w.ids.tool_body,
        pin_model,
        50,
        np.random.default_rng(8),
    )
    assert p < 1e-9 and r < 1e-9 and j < 1e-8, (p, r, j)
    np.testing.assert_allclose(w.q_min, pin_model.q_min)
    np.testing.assert_allclose(w.qd_max, pin_model.qd_max)


def test_peg_point_jacobian_matches_finite_difference_of_the_world_peg_point():
    """The controller's point Jacobian (true offset) vs a finite difference of MuJoCo's
    nominal peg point site, on random configurations."""
    from sim.world import open_world

    w = open_world("tasks/cylinder.yaml", trial=1, randomize=False)
    model = RobotModel.from_urdf(w.urdf_path, point_offset=w.true_peg_point_offset)
    rng = np.random.default_rng(3)
    h = 1e-6
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 6)
        np.testing.assert_allclose(model.point(q), w.fk_tcp(q)[0], atol=1e-12)
        Jfd = np.column_stack(
            [(w.fk_tcp(q + h * e)[0] - w.fk_tcp(q - h * e)[0]) / (2 * h) for e in np.eye(6)]
        )
        np.testing.assert_allclose(model.point_jacobian(q), Jfd, atol=1e-8)
