"""The eye-in-hand world: Pinocchio and MuJoCo agree on the wrist camera; the rendered
port segments to its true region; the taught goal's observability follows the port."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from qpservo.control.eye_in_hand import ArmCamera, MomentGoal
from qpservo.features import plane_tilt
from qpservo.perception.port_segmentation import ClassicalPortSegmenter
from qpservo.perception.region_observation import observe_region
from qpservo.task.eye_in_hand import EyeInHandTask
from sim.port_world import PortWorld
from sim.scene import JOINTS, URDF_PATH


def _world(keyed: bool, seed: int = 2) -> PortWorld:
    return PortWorld(EyeInHandTask(name="t", description="d", port={"keyed": keyed}), seed=seed)


def test_pinocchio_and_mujoco_agree_on_the_wrist_camera():
    cam = ArmCamera.from_urdf(URDF_PATH)
    np.testing.assert_allclose(cam.T_fc[:3, 3], [0.0, -0.055, 0.03], atol=1e-12)
    model = mujoco.MjSpec.from_file(str(URDF_PATH)).compile()
    data = mujoco.MjData(model)
    qadr = [model.jnt_qposadr[model.joint(j).id] for j in JOINTS]
    vadr = [model.jnt_dofadr[model.joint(j).id] for j in JOINTS]
    body = model.body("wrist_camera_optical").id
    jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    rng = np.random.default_rng(11)
    for _ in range(50):
        q = rng.uniform(cam.q_min, cam.q_max)
        data.qpos[qadr] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        T = cam.camera_pose(q)
        np.testing.assert_allclose(data.xpos[body], T[:3, 3], atol=1e-9)
        np.testing.assert_allclose(data.xmat[body].reshape(3, 3), T[:3, :3], atol=1e-9)
        mujoco.mj_jacBody(model, data, jp, jr, body)
        R = T[:3, :3]
        J_mj = np.vstack([R.T @ jp[:, vadr], R.T @ jr[:, vadr]])  # camera-frame twist
        np.testing.assert_allclose(cam.camera_jacobian(q), J_mj, atol=1e-8)


@pytest.mark.parametrize("keyed", [True, False], ids=["keyed", "keyless"])
def test_desired_view_segments_to_the_true_region_and_sets_observability(keyed):
    w = _world(keyed)
    try:
        rgb, depth = w.desired_view()
        truth = w.region_mask(w.desired_q)
        masks = ClassicalPortSegmenter().segment(rgb)
        top = masks["port_top"]
        assert (top & truth).sum() / (top | truth).sum() > 0.95
        obs = observe_region(masks["port_top_soft"], depth, w.intrinsics)
        goal = MomentGoal(obs.moments, 0.15, plane=obs.plane)
        assert goal.alpha_observable == keyed
        # the taught plane: parallel to the image at 15 cm (1/Z = C)
        assert np.abs(plane_tilt(obs.plane)).max() < 1e-4
        assert obs.plane[2] == pytest.approx(1 / 0.15, rel=1e-4)
        # the start view: port fully in the image, plane tilted as drawn
        rgb0, depth0 = w.capture_rgbd()
        m0 = ClassicalPortSegmenter().segment(rgb0)["port_top"]
        rows, cols = np.nonzero(m0)
        assert rows.min() > 5 and cols.min() > 5 and rows.max() < 474 and cols.max() < 634
        assert w.truth().error["lateral_mm"] > 0.5
    finally:
        w.close()


def test_ik_camera_puts_the_camera_at_the_asked_pose():
    from qpservo.task.port import start_pose

    w = _world(True)
    try:
        for seed in range(3):
            T = w.T_wp @ start_pose(seed, lateral_m=0.02, depth_m=0.01, yaw_deg=90, tilt_deg=3)
            np.testing.assert_allclose(w.camera_pose(w.ik_camera(T)), T, atol=1e-6)
    finally:
        w.close()
