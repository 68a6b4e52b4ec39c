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


def _episode(world, perception=None, *, chain=None, **success):
    task = EyeInHandTask(
        name="fake", description="d", success=success or {"max_time_s": 0.2},
        perception=perception or {},
    )  # fmt: skip
    servo = EyeInHandServo(FreeCamera(), K, (320, 240), task.controller)
    seg = None if chain is not None else ClassicalPortSegmenter()
    return PortEpisode(
        task, world, world, world, servo=servo, segmenter=seg, chain=chain,
        report=port_report(None),
    )  # fmt: skip


def _matched_chain():
    from qpservo.perception.port_chain import PortChain

    return PortChain(ClassicalPortSegmenter(), features="matched", angle="grey")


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
    s = rep["safety"]  # measured from the true poses and the simulated joints
    assert 0.02 < s["peak_camera_speed_m_s"] <= 1.05 * s["camera_speed_bound_m_s"]
    assert 0.0 < s["peak_joint_speed_ratio"] <= 1.0 and s["within_bounds"] is True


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


class _DepthWorld(FakeWorld):
    """The taught image every frame, the depth image at ``z`` [m] (taught at 0.15 m)."""

    def __init__(self, z):
        super().__init__([])
        self.z = z

    def capture_rgbd(self):
        return _ring_image(), np.full((240, 320), self.z)


@pytest.mark.parametrize("z, ok", [(0.15, True), (0.1515, False)])
def test_settled_features_the_depth_image_contradicts_end_in_a_safe_stop(z, ok):
    """The image features settle at once (the taught image); the depth image then puts
    the port 0 mm / 1.5 mm from the taught distance: converged / a safe stop saying so,
    never a success, zero velocity last."""
    w = _DepthWorld(z)
    rep = _episode(w, None, max_time_s=2.0).run()
    assert rep["depth_disagreement_mm"] == pytest.approx(1e3 * (z - 0.15), abs=1e-6)
    if ok:
        assert rep["status"] == "ok" and rep["stop_reason"].startswith("converged")
    else:
        assert rep["status"] == "failed" and rep["success"] is not True
        assert rep["stop_reason"].startswith("safe stop: the image features settled")
        assert "+1.50 mm" in rep["stop_reason"]
    assert not np.any(w.commands[-1])


def test_plane_distance_along_the_centroid_ray():
    """1/Z = A x + B y + C at the centroid (x_g, y_g): closed form."""
    from qpservo.control.eye_in_hand import RegionObservation
    from qpservo.features import Moments
    from qpservo.run.eye_in_hand import depth_disagreement_mm, plane_distance_m

    sq = [np.array([[0.1, 0.2], [0.3, 0.2], [0.3, 0.4], [0.1, 0.4]])]  # centroid (0.2, 0.3)
    m = Moments.from_polygon(sq)
    obs = RegionObservation(m, sq[0], (1.0, -2.0, 6.0))
    assert plane_distance_m(obs) == pytest.approx(1.0 / (0.2 - 0.6 + 6.0))
    taught = RegionObservation(m, sq[0], (0.0, 0.0, 1.0 / 0.15))
    assert depth_disagreement_mm(obs, taught) == pytest.approx(1e3 * (1 / 5.6 - 0.15))
    assert plane_distance_m(RegionObservation(m, sq[0], None)) is None


def test_safety_record_of_an_episode():
    """The report's safety block: the FakeWorld has no truth and no joint speeds, so the
    peaks are zero and within the bounds; the bound is the controller's."""
    w = _DepthWorld(0.15)
    rep = _episode(w, None, max_time_s=0.5).run()
    s = rep["safety"]
    assert s["camera_speed_bound_m_s"] == pytest.approx(0.10)
    assert s["within_bounds"] is True and s["contact_force_N"] is None


class _RacingWorld(FakeWorld):
    """Reports joint speeds well past the camera speed bound after a few ticks (a drive that
    does not follow its command), whatever was commanded."""

    def joint_velocities(self):
        fast = len(self.commands) > 3
        return np.array([0.4, 0.0, 0.0, 0.0, 0.0, 0.0]) if fast else np.zeros(6)


def test_a_camera_moving_past_the_guard_is_a_safe_stop():
    """The QP bounds the command; the measured motion is guarded too: past 1.5x the speed
    bound the episode stops (zero velocity last) and fails with the measured speed."""
    w = _RacingWorld([])
    rep = _episode(w, None, max_time_s=1.0).run()
    assert rep["status"] == "failed", rep["stop_reason"]
    assert (
        "camera moves at 0.400 m/s" in rep["stop_reason"] and "0.1 m/s bound" in rep["stop_reason"]
    )
    assert len(w.commands) <= 6  # stopped at the first tick it saw the speed
    np.testing.assert_array_equal(w.commands[-1], np.zeros(6))


class MovingWorld(FakeWorld):
    """FakeWorld whose joints follow the command at a bounded acceleration (rad/s^2) over
    each tick, and whose camera takes ``capture_s`` of the clock per frame."""

    def __init__(self, frames, *, accel=3.0, capture_s=0.0):
        super().__init__(frames)
        self.qd, self.cmd, self.accel, self.capture_s = np.zeros(6), np.zeros(6), accel, capture_s

    def command_joint_velocity(self, qd):
        super().command_joint_velocity(qd)
        self.cmd = np.asarray(qd, float).copy()

    def joint_velocities(self):
        return self.qd.copy()

    def capture_rgbd(self):
        self.t += self.capture_s
        return super().capture_rgbd()

    def tick(self):
        step = self.accel * self.control_period_s
        self.qd = self.qd + np.clip(self.cmd - self.qd, -step, step)
        return super().tick()


def test_every_exit_stops_and_waits_for_the_arm_to_rest():
    """The stereo loop's exit discipline: at the timeout the stop is commanded and the clock
    runs on until the joints are still; the report's ``stop`` says how long that took."""
    w = MovingWorld([])
    rep = _episode(w).run()
    assert rep["stop_reason"].startswith("timeout")
    stop = rep["stop"]
    assert stop["joint_speed_rad_s"] > 0.0  # it was moving when the stop was commanded
    assert stop["still_after_s"] is not None and stop["still_after_s"] > 0.0
    assert np.abs(w.qd).max() < 5e-3  # at rest when the report was written
    np.testing.assert_array_equal(w.commands[-1], np.zeros(6))
    assert rep["watchdog_trips_s"] == []


def test_a_slow_frame_trips_the_watchdog_before_the_next_command():
    """A camera taking 0.15 s a frame (past the 0.1 s watchdog): after each frame's
    perception the watchdog stops the arm before the late command goes out."""
    w = MovingWorld([], capture_s=0.15)
    rep = _episode(w, max_time_s=0.5).run()
    assert len(rep["watchdog_trips_s"]) >= 2
    moving = [k for k, c in enumerate(w.commands) if np.any(c)]
    assert moving and all(not np.any(w.commands[k + 1]) for k in moving[:-1])  # a stop after each


def _keyed_image(hinge=True):
    img = _ring_image()
    if hinge:
        img[114:127, 200:216] = (200, 202, 206)  # the key, right of the ring
    return img


def test_a_hidden_key_at_convergence_is_a_safe_stop_with_the_reason():
    """Keyed taught view, frames equal to it but for the key (painted over): the matched
    features settle, the grey image cannot resolve the angle (no key), so the episode
    ends in a safe stop saying so -- not a success, not a silent failure."""

    class KeyedWorld(FakeWorld):
        def desired_view(self):
            return _keyed_image(), np.full((240, 320), 0.15)

        def capture_rgbd(self):
            return _keyed_image(hinge=False), np.full((240, 320), 0.15)

    w = KeyedWorld([])
    rep = _episode(w, chain=_matched_chain(), max_time_s=2.0).run()
    assert rep["alpha_observable"] is True
    assert rep["status"] == "failed", rep["stop_reason"]
    assert "the angle is not resolved" in rep["stop_reason"]
    np.testing.assert_array_equal(w.commands[-1], np.zeros(6))


def test_the_same_keyed_view_converges():
    """The control for the test above: with the key visible the episode converges."""

    class KeyedWorld(FakeWorld):
        def desired_view(self):
            return _keyed_image(), np.full((240, 320), 0.15)

        def capture_rgbd(self):
            return _keyed_image(), np.full((240, 320), 0.15)

    rep = _episode(KeyedWorld([]), chain=_matched_chain(), max_time_s=2.0).run()
    assert rep["status"] == "ok" and rep["stop_reason"].startswith("converged"), rep["stop_reason"]


def test_sigterm_mid_run_stops_the_arm_and_writes_the_report():
    """A Terminated (SIGTERM through terminate_on_signals) raised mid-run: the arm is
    stopped and waited for, the report says terminated, and the signal goes on up."""
    import signal

    from qpservo.run.safety import Terminated

    class Killed(MovingWorld):
        def capture_rgbd(self):
            if len(self.commands) >= 3:
                raise Terminated(signal.SIGTERM)
            return super().capture_rgbd()

    w = Killed([])
    ep = _episode(w, max_time_s=1.0)
    with pytest.raises(Terminated):
        ep.run()
    assert ep.result["status"] == "terminated" and "SIGTERM" in ep.result["stop_reason"]
    assert ep.result["stop"]["still_after_s"] is not None
    np.testing.assert_array_equal(w.commands[-1], np.zeros(6))
