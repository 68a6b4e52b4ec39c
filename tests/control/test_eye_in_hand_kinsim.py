"""The eye-in-hand moment servo on the kinematic simulation (free camera, exact images)."""

from __future__ import annotations

import numpy as np
import pytest

from qpservo.control.eye_in_hand import EyeInHandServo, FreeCamera, MomentGoal
from qpservo.settings.eye_in_hand import EyeInHandSettings
from qpservo.task.port import PortSpec
from qpservo.testing import eye_in_hand_kinsim as ks
from qpservo.testing.planar_projector import PlanarTarget


@pytest.mark.parametrize("keyed", [True, False], ids=["keyed", "keyless"])
def test_seeds_converge_without_overshoot_on_straight_centroid_paths(keyed):
    for seed in range(4):
        r = ks.run(seed, keyed=keyed)
        assert r.converged, (seed, r.final)
        assert r.final["lateral_mm"] <= ks.TOL_LATERAL_MM
        assert r.final["depth_mm"] <= ks.TOL_DEPTH_MM
        assert r.final["tilt_deg"] < 0.1
        assert max(r.overshoot.values()) <= 0.05, r.overshoot
        assert r.path_deviation_px <= 2.0
        if keyed:
            assert r.alpha_controlled and r.final["yaw_deg"] <= ks.TOL_YAW_DEG
        else:
            assert not r.alpha_controlled and "alpha" not in r.errors


def test_keyless_port_holds_w_z_every_tick_and_says_why():
    port = PortSpec(keyed=False)
    target = PlanarTarget(tuple(port.region_contours()), np.eye(4))
    goal = MomentGoal(target.moments(ks.desired_pose(0.15)), 0.15)
    assert not goal.alpha_observable
    servo = EyeInHandServo(FreeCamera(), ks.K_DEFAULT, ks.SIZE_DEFAULT)
    T = ks.start_pose(7)
    for _ in range(5):
        v, rec = servo.tick(np.zeros(6), ks.observe(target, T), goal, 1 / 30)
        assert "w_z" in rec.held and abs(rec.v_cmd[5]) < 1e-9
        assert rec.alpha_decision.startswith("unobservable")
        assert np.linalg.norm(v) > 0
        T = ks.move_camera(T, v, 1 / 30)


def test_paper_4dof_mode_converges_from_an_untilted_start():
    s = EyeInHandSettings(dof="4dof")
    port = PortSpec()
    target = PlanarTarget(tuple(port.region_contours()), np.eye(4))
    T_des = ks.desired_pose(0.15)
    goal = MomentGoal(target.moments(T_des), 0.15)
    servo = EyeInHandServo(FreeCamera(), ks.K_DEFAULT, ks.SIZE_DEFAULT, s)
    T = T_des.copy()
    T[:3, 3] += [0.02, -0.015, 0.04]
    T[:3, :3] = T[:3, :3] @ ks.rotation((0, 0, 1), 0.3)
    for _ in range(300):
        v, rec = servo.tick(np.zeros(6), ks.observe(target, T), goal, 1 / 30)
        assert set(rec.held) == {"w_x", "w_y"}
        T = ks.move_camera(T, v, 1 / 30)
    err = ks.pose_error(T, T_des)
    assert err["lateral_mm"] < 0.5 and err["depth_mm"] < 1 and err["yaw_deg"] < 0.5


def test_intrinsics_error_of_5_percent_still_converges():
    """The servo's K is 5 % off in focal length and 4 px off in the principal point: the
    features it computes are biased alike at the start and the goal, so it converges."""
    K_bad = ks.K_DEFAULT.copy()
    K_bad[0, 0] *= 1.05
    K_bad[1, 1] *= 1.05
    K_bad[:2, 2] += [4.0, -4.0]
    port = PortSpec()
    target = PlanarTarget(tuple(port.region_contours()), np.eye(4))
    T_des = ks.desired_pose(0.15)
    K_true = ks.K_DEFAULT
    M = np.linalg.inv(K_bad) @ K_true  # true normalised -> what the servo believes

    def believed(T):
        """What the servo measures through K_bad: points moved by M, the depth image's
        plane fitted in those coordinates."""
        cs = [c @ M[:2, :2].T + M[:2, 2] for c in target.image_contours(T)]
        A, B, C = target.plane(T)
        Mi = np.linalg.inv(M)  # believed -> true normalised
        a, b = np.array([A, B]) @ Mi[:2, :2]
        return ks.RegionObservation.from_contours(cs, plane=(a, b, A * Mi[0, 2] + B * Mi[1, 2] + C))

    g = believed(T_des)
    goal = MomentGoal(g.moments, 0.15, plane=g.plane)
    servo = EyeInHandServo(FreeCamera(), K_bad, ks.SIZE_DEFAULT)
    T = ks.start_pose(3)
    for _ in range(300):
        v, _ = servo.tick(np.zeros(6), believed(T), goal, 1 / 30)
        T = ks.move_camera(T, v, 1 / 30)
    err = ks.pose_error(T, T_des)
    assert err["lateral_mm"] < 0.5 and err["depth_mm"] < 1 and err["yaw_deg"] < 0.5
