"""The eye-in-hand episode loop: zero velocity on every exit, and one short MuJoCo run
through ``qpservo run`` with its report and pictures."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from qpservo.control.eye_in_hand import EyeInHandServo, FreeCamera
from qpservo.perception.port_segmentation import ClassicalPortSegmenter
from qpservo.run.eye_in_hand import PortEpisode, port_report
from qpservo.task.eye_in_hand import EyeInHandTask

K = np.array([[385.0, 0, 159.5], [0, 385.0, 119.5], [0, 0, 1]])


def _ring_image(r_out=40, r_in=26):
    v, u = np.mgrid[:240, :320]
    d2 = (u - 160.3) ** 2 + (v - 120.2) ** 2
    img = np.empty((240, 320, 3), np.uint8)
    img[:] = (140, 20, 25)
    img[d2 <= r_out**2] = (200, 202, 206)
    img[d2 <= r_in**2] = (8, 8, 9)
    return img


class FakeWorld:
    """Robot + RGB-D camera + clock without a simulator; records every command."""

    dof = 6
    control_period_s = 1 / 30
    image_size = (320, 240)
    intrinsics = K

    def __init__(self, frames, *, fail_q=False):
        self.frames, self.fail_q, self.t, self.commands = list(frames), fail_q, 0.0, []

    def desired_view(self):
        return _ring_image(), np.full((240, 320), 0.15)

    def capture_rgbd(self):
        img = self.frames.pop(0) if self.frames else _ring_image(36, 23)
        return img, np.full((240, 320), 0.16)

    def joint_positions(self):
        if self.fail_q:
            raise RuntimeError("encoder read failed")
        return np.zeros(6)

    def command_joint_velocity(self, qd):
        self.commands.append(np.asarray(qd, float).copy())

    def now(self):
        return self.t

    def tick(self):
        self.t += self.control_period_s
        return self.t


def _episode(world, perception=None, **success):
    task = EyeInHandTask(
        name="fake", description="d", success=success or {"max_time_s": 0.2},
        perception=perception or {},
    )  # fmt: skip
    servo = EyeInHandServo(FreeCamera(), K, (320, 240), task.controller)
    return PortEpisode(
        task, world, world, world, servo=servo, segmenter=ClassicalPortSegmenter(),
        report=port_report(None),
    )  # fmt: skip


def test_port_lost_stops_with_zero_velocity():
    paint = np.zeros((240, 320, 3), np.uint8)
    paint[:] = (140, 20, 25)
    w = FakeWorld([_ring_image(36, 23), _ring_image(36, 23), paint])
    rep = _episode(w, {"max_lost_frames": 0}).run()
    assert rep["status"] == "failed" and rep["stop_reason"].startswith("port lost")
    assert np.linalg.norm(w.commands[1]) > 0  # it was moving
    np.testing.assert_array_equal(w.commands[-1], np.zeros(6))
    assert rep["alpha_observable"] is False and "unobservable" in rep["observability"]


def test_timeout_and_crash_both_end_with_zero_velocity():
    w = FakeWorld([])
    rep = _episode(w).run()
    assert rep["stop_reason"].startswith("timeout")
    np.testing.assert_array_equal(w.commands[-1], np.zeros(6))
    w = FakeWorld([], fail_q=True)
    with pytest.raises(RuntimeError, match="encoder"):
        _episode(w).run()
    assert len(w.commands) == 1 and not np.any(w.commands[0])


@pytest.mark.skipif(
    os.environ.get("MUJOCO_GL", "egl") == "disabled", reason="no offscreen rendering"
)
def test_one_short_mujoco_episode_through_the_cli(tmp_path):
    from qpservo.cli.main import main

    out = tmp_path / "run"
    code = main(
        ["run", "tasks/refuel_port.yaml", "--seed", "3", "--image-size", "320x240",
         "--out", str(out), "--no-video"]
    )  # fmt: skip
    rep = json.loads((out / "report.json").read_text())
    assert code == 0 and rep["success"] is True, rep
    assert rep["alpha_observable"] is True
    fe = rep["final_pose_error"]
    assert fe["lateral_mm"] <= 0.5 and fe["depth_mm"] <= 1.0 and fe["yaw_deg"] <= 0.5
    assert set(rep["final_feature_errors"]) == {"x_n", "y_n", "a_n", "alpha", "t_x", "t_y"}
    assert rep["convergence_time_s"] < 10.0 and rep["infeasible_ticks"] == 0
    assert (out / "error.png").stat().st_size > 0 and (out / "snapshots.png").stat().st_size > 0


def test_rejected_matches_are_counted_then_a_safe_stop():
    """features: matched; frames of all-steel clutter (no port shape): each is rejected
    with zero velocity commanded, and the 6th in a row stops the episode."""
    from qpservo.perception.port_chain import PortChain

    clutter = np.full((240, 320, 3), 200, np.uint8)
    w = FakeWorld([_ring_image(36, 23)] * 3 + [clutter] * 10)
    task = EyeInHandTask(
        name="fake", description="d", success={"max_time_s": 2.0},
        perception={"features": "matched", "max_lost_frames": 5},
    )  # fmt: skip
    servo = EyeInHandServo(FreeCamera(), K, (320, 240), task.controller)
    chain = PortChain(ClassicalPortSegmenter(), features="matched", match=task.perception.match)
    rep = PortEpisode(
        task, w, w, w, servo=servo, chain=chain, report=port_report(None)
    ).run()  # fmt: skip
    assert rep["status"] == "failed" and "safe stop after 6 frames" in rep["stop_reason"]
    assert "rejected" in rep["stop_reason"]
    p = rep["perception"]
    assert p["frames"]["cold"] == 1 and p["frames"]["tracked"] == 2
    assert p["frames"]["rejected"] == 6 and p["max_lost_run"] == 6
    assert np.linalg.norm(w.commands[1]) > 0  # it was moving
    assert all(not np.any(c) for c in w.commands[3:])  # zero on every rejected frame
