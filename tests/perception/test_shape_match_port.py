"""Shape matching on MuJoCo renders of the keyed refuelling port: the hinge beside the ring
(6 % of the edge points) gives the angle, where a plain coarse search ranks it by noise."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from qpservo.perception.shape_match import ShapeModel  # noqa: E402
from qpservo.task.eye_in_hand import EyeInHandTask  # noqa: E402
from qpservo.task.port import start_pose  # noqa: E402

port_world = pytest.importorskip("sim.port_world")


def _angle(world, q) -> float:
    x_c = world.camera_pose(q)[:3, :3].T @ world.T_wp[:3, 0]
    return float(np.degrees(np.arctan2(x_c[1], x_c[0])))


def _centre(world, q) -> np.ndarray:
    p = np.linalg.inv(world.camera_pose(q)) @ world.T_wp[:, 3]
    x = world.intrinsics @ p[:3]
    return x[:2] / x[2]


def test_keyed_port_pose_and_angle_on_renders():
    task = EyeInHandTask(name="t", description="d", port={"keyed": True})
    with port_world.PortWorld(task, seed=1) as w:
        rgb, _ = w.desired_view()
        model = ShapeModel.from_image(rgb, w.region_mask(w.desired_q))
        assert model.rotation_observable and model.rotation_weak
        ref, a0 = _centre(w, w.desired_q), _angle(w, w.desired_q)
        for seed in range(6):
            T = w.T_wp @ start_pose(500 + seed, lateral_m=0.03, depth_m=0.015, yaw_deg=180,
                                    tilt_deg=2)  # fmt: skip
            q = w.ik_camera(T)
            img, _ = w.render_at(q)
            (m,) = model.find(img, min_score=0.5)
            a = np.radians(m.axis_angle_deg)
            r = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
            p = np.array([m.x, m.y]) + r @ np.diag([m.scale_x, m.scale_y]) @ (ref - model.ref)
            assert np.hypot(*(p - _centre(w, q))) < 1.0
            err = abs((m.angle_deg - (_angle(w, q) - a0) + 180.0) % 360.0 - 180.0)
            assert err < 1.0, f"seed {seed}: angle off by {err:.1f} deg (score {m.score:.3f})"
