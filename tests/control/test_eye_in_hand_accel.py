"""EyeInHandServo's optional joint-acceleration row: each command within one tick's
reach of the last one, so a jump of the command is ramped (the robot never realises
velocities the QP did not check)."""

from __future__ import annotations

import numpy as np

from qpservo.control.eye_in_hand import EyeInHandServo, FreeCamera, MomentGoal
from qpservo.settings.eye_in_hand import EyeInHandSettings
from qpservo.task.port import PortSpec
from qpservo.testing import eye_in_hand_kinsim as ks
from qpservo.testing.planar_projector import PlanarTarget

DT = 1 / 30


def _setup(accel):
    target = PlanarTarget(tuple(PortSpec().region_contours()), np.eye(4))
    goal = MomentGoal(target.moments(ks.desired_pose(0.15)), 0.15)
    s = EyeInHandSettings(joint_acceleration_rad_s2=accel)
    cam = FreeCamera(max_twist=1.0)
    return target, goal, EyeInHandServo(cam, ks.K_DEFAULT, ks.SIZE_DEFAULT, s)


def test_commands_ramp_from_rest_within_the_acceleration_bound():
    target, goal, servo = _setup(0.3)
    T = ks.start_pose(3)
    free = EyeInHandServo(FreeCamera(max_twist=1.0), ks.K_DEFAULT, ks.SIZE_DEFAULT)
    v_free, _ = free.tick(np.zeros(6), ks.observe(target, T), goal, DT)
    step = 0.9 * 0.3 * DT
    assert np.abs(v_free).max() > 3 * step  # without the row: a jump from rest
    qd_now = np.zeros(6)
    for _ in range(10):
        v, rec = servo.tick(np.zeros(6), ks.observe(target, T), goal, DT, qd_now=qd_now)
        assert rec.status == "optimal"
        assert np.abs(v - qd_now).max() <= step + 1e-9
        qd_now = v
        T = ks.move_camera(T, v, DT)
    assert np.abs(qd_now).max() > 5 * step  # it does speed up, one step per tick


def test_without_a_last_command_the_row_is_inactive():
    target, goal, servo = _setup(0.3)
    T = ks.start_pose(3)
    v, _ = servo.tick(np.zeros(6), ks.observe(target, T), goal, DT)
    assert np.abs(v).max() > 3 * 0.9 * 0.3 * DT
