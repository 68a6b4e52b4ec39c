"""Behaviour of the simulated world: servoing, limits, gripper, success scoring, randomness."""

import numpy as np
import pytest

from qpservo.interfaces import Clock, Robot, StereoCamera
from qpservo.model.kinematics import RobotModel
from qpservo.task.spec import Task
from qpservo.testing.scripted import goto_true_point
from sim.world import open_world

TASK = "tasks/cylinder.yaml"


@pytest.fixture()
def world():
    w = open_world(TASK, trial=1, randomize=False)
    yield w
    w.close()


def test_implements_the_controller_interfaces(world):
    assert isinstance(world, Robot) and isinstance(world, StereoCamera)
    assert isinstance(world, Clock)
    assert world.dof == 6 and world.image_size == (640, 480)
    assert world.control_period_s == pytest.approx(1 / 30)
    assert world.physics_dt <= 1 / 500
    t = world.tick()
    assert t == pytest.approx(1 / 30) and world.now() == pytest.approx(t)
    import json

    json.dumps(world.truth().as_dict())
    json.dumps(world.success(settle=False).as_dict())


def test_trial_start_matches_the_task_file(world):
    task = Task.from_yaml(TASK)
    np.testing.assert_allclose(world.joint_positions(), task.scene.trials[0].q0_rad, atol=1e-9)
    tr = world.truth()
    np.testing.assert_allclose(tr.hole_point[:2], task.scene.trials[0].hole_xy_m, atol=1e-12)
    assert tr.hole_point[2] == pytest.approx(task.hole.length_m + task.scene.fixture_floor_m)
    gap = tr.peg_point - tr.hole_point
    assert 0.08 <= np.linalg.norm(gap) <= 0.18 and gap[2] > 0.05  # above and beside
    for s in ("left", "right"):
        for px in (tr.peg_px[s], tr.hole_px[s]):
            assert 20 < px[0] < 620 and 20 < px[1] < 460


def test_commanded_velocities_are_tracked_and_the_peg_follows_the_kinematics(world):
    model = RobotModel.from_urdf(world.urdf_path, point_offset=world.true_peg_point_offset)
    qd = np.array([0.10, -0.08, 0.12, 0.15, -0.15, 0.25])
    q_start = world.joint_positions()
    world.command_joint_velocity(qd)
    ticks = 45
    for _ in range(ticks):
        world.tick()
    # after the acceleration ramp the measured velocity equals the command
    np.testing.assert_allclose(world.joint_velocities(), qd, atol=2e-4)
    # integrated motion: command * time minus the ramp's lag, up to the discretisation of the
    # ramp (a few physics steps' worth of motion); the leading axis ramps at the limit and
    # the others with it (UR speedj), so every joint's ramp lasts v_lead / a: lag v v_lead / 2a
    a = world.task.scene.accel_limit_rad_s2
    expected = q_start + qd * ticks / 30 - qd * np.abs(qd).max() / (2 * a)
    np.testing.assert_allclose(world.joint_positions(), expected, atol=3 * world.physics_dt * 0.25)
    # the peg's bottom centre is where Pinocchio says, within 0.05 mm while moving (the weld's
    # compliance), and within 0.1 mm of the commanded (integrated) motion
    peg = world.truth().peg_point
    assert np.linalg.norm(peg - model.point(world.joint_positions())) < 5e-5
    assert np.linalg.norm(peg - model.point(expected)) < 1e-4
    world.command_joint_velocity(np.zeros(6))
    for _ in range(15):
        world.tick()
    assert np.abs(world.joint_velocities()).max() < 1e-3
    assert np.linalg.norm(world.truth().peg_point - model.point(world.joint_positions())) < 1e-4


def test_acceleration_limit(world):
    world.command_joint_velocity(np.full(6, 1.0))
    world.tick()
    a = world.task.scene.accel_limit_rad_s2
    # the reference ramps at exactly the limit; the servo follows it with a small overshoot
    assert np.abs(world.arm.qd_ref).max() == pytest.approx(a * world.control_period_s)
    assert np.abs(world.joint_velocities()).max() <= a * world.control_period_s * 1.1


def test_speed_and_position_limits_are_enforced(world):
    world.command_joint_velocity(np.array([0, 0, 0, 0, 0, 50.0]))  # far above 2 pi rad/s
    for _ in range(90):
        world.tick()
    assert abs(world.joint_velocities()[5]) <= world.qd_max[5] * 1.001
    # position limit: spin the last wrist (no collisions on the way) into its +2 pi limit
    w = open_world(TASK, trial=1, randomize=False)
    w.command_joint_velocity(np.array([0, 0, 0, 0, 0, 6.0]))
    for _ in range(120):
        w.tick()
    q = w.joint_positions()[5]
    assert w.q_max[5] - 1e-2 < q <= w.q_max[5] + 1e-3
    assert abs(w.joint_velocities()[5]) < 1e-2  # stopped at the limit
    with pytest.raises(ValueError, match="shape"):
        w.command_joint_velocity(np.zeros(5))
    with pytest.raises(ValueError, match="finite"):
        w.command_joint_velocity(np.array([np.nan, 0, 0, 0, 0, 0]))


def test_release_drops_the_peg_and_grasp_picks_it_up_again(world):
    z0 = world.truth().peg_point[2]
    world.release()
    assert not world.grasped
    for _ in range(6):
        world.tick()
    z1 = world.truth().peg_point[2]
    assert z0 - z1 > 0.03  # falling freely, not held
    # a fresh world: open, then close again while the peg is still between the fingers
    w = open_world(TASK, trial=1, randomize=False)
    w.set_gripper(False)
    w.set_gripper(True)
    assert w.grasped
    z0 = w.truth().peg_point[2]
    for _ in range(10):
        w.tick()
    assert abs(w.truth().peg_point[2] - z0) < 2e-4
    # closing on nothing grasps nothing
    w.release()
    for _ in range(10):
        w.tick()
    w.grasp()
    assert not w.grasped


def test_peg_dropped_over_the_hole_is_a_success(world):
    hole = world.truth().hole_point
    world.place_peg(hole + [0, 0, 0.005])
    rep = world.success()
    assert rep.success, rep.reasons
    assert rep.depth_m > 0.040 and rep.tilt_rad < 0.02 and not rep.collision_before_insertion


def test_peg_dropped_5mm_off_axis_is_a_failure(world):
    hole = world.truth().hole_point
    world.place_peg(hole + [0.005, 0, 0.005])
    rep = world.success()
    assert not rep.success
    assert rep.collision_before_insertion  # it hits the rim before entering


def test_peg_beside_the_fixture_is_not_in_the_hole(world):
    hole = world.truth().hole_point
    world.place_peg(np.array([hole[0] + 0.12, hole[1], 0.002]))  # on the table, 12 cm away
    rep = world.success()
    assert not rep.success and "not in the hole" in " ".join(rep.reasons)
    assert rep.insertion_started_s is None


def test_held_peg_is_not_a_success(world):
    rep = world.success()
    assert not rep.success and "peg not released" in rep.reasons


def test_seeded_randomisation_is_deterministic_and_bounded():
    a = open_world(TASK, seed=5, trial=2)
    b = open_world(TASK, seed=5, trial=2)
    c = open_world(TASK, seed=6, trial=2)
    np.testing.assert_array_equal(a.joint_positions(), b.joint_positions())
    np.testing.assert_array_equal(a.true_projection("left"), b.true_projection("left"))
    np.testing.assert_array_equal(a.peg_point_offset_guess, b.peg_point_offset_guess)
    assert not np.allclose(a.true_projection("left"), c.true_projection("left"))
    amp = a.task.scene.randomization
    nominal = a.task.scene.trials[1].hole_xy_m
    assert np.abs(a.truth().hole_point[:2] - nominal).max() <= amp.hole_xy_m + 1e-12
    err = a.task.controller.peg_offset_error_m
    assert np.linalg.norm(a.peg_point_offset_guess - a.true_peg_point_offset) == pytest.approx(err)
    # jittered starts are still tool-down (IK keeps the orientation)
    model = RobotModel.from_urdf(a.urdf_path)
    assert model.flange_pose(a.joint_positions())[2, 2] < -0.999
    r = open_world(TASK, seed=11, trial=None)  # random configuration
    tr = r.truth()
    assert 0.08 <= np.linalg.norm(tr.peg_point - tr.hole_point) <= 0.16


def test_bad_arguments_are_clear_errors():
    with pytest.raises(ValueError, match="1-based"):
        open_world(TASK, trial=0)
    with pytest.raises(ValueError, match="left"):
        open_world(TASK, trial=1).true_projection("middle")


def _goto(w, model, target, *, tol, vmax, tmax=10.0):
    """Resolved-rate motion of the true peg point with the orientation held."""
    assert w.control_period_s == pytest.approx(1 / 30)
    return goto_true_point(w, model, target, tol_m=tol, speed_m_s=vmax, timeout_s=tmax)


@pytest.mark.parametrize("task", ["cylinder", "square", "hexagon"])
def test_an_oracle_insertion_through_the_robot_succeeds(task):
    """Align 3 cm above the rim, descend 35 mm, release: success, and no collision before."""
    w = open_world(f"tasks/{task}.yaml", seed=3, trial=2)
    model = RobotModel.from_urdf(w.urdf_path, point_offset=w.true_peg_point_offset)
    hole = w.truth().hole_point
    assert _goto(w, model, hole + [0, 0, 0.03], tol=2e-4, vmax=0.08)
    w.mark_insertion_started()
    assert _goto(w, model, hole + [0, 0, -0.035], tol=1e-3, vmax=0.02)
    w.release()
    rep = w.success()
    assert rep.success, rep.reasons
    assert rep.max_force_before_insertion_N == 0.0


def test_a_peg_pushed_onto_the_rim_off_axis_stays_on_it_and_counts_as_a_collision():
    w = open_world("tasks/square.yaml", seed=1, trial=1, randomize=False)
    model = RobotModel.from_urdf(w.urdf_path, point_offset=w.true_peg_point_offset)
    hole = w.truth().hole_point
    off = np.array([0.005, 0.0, 0.0])  # twice the 2.5 mm clearance
    assert _goto(w, model, hole + off + [0, 0, 0.02], tol=2e-4, vmax=0.08)
    _goto(w, model, hole + off + [0, 0, -0.03], tol=1e-4, vmax=0.02, tmax=2.0)
    tr = w.truth()
    assert tr.insertion_depth_m < 0.002  # resting on the rim, not sunk through the wall
    assert tr.contact_force_N > 10 and tr.max_force_before_insertion_N > 10
    w.release()
    assert w.success().collision_before_insertion


def test_a_hard_push_into_the_rim_triggers_a_protective_stop():
    w = open_world("tasks/cylinder.yaml", seed=1, trial=1, randomize=False)
    model = RobotModel.from_urdf(w.urdf_path, point_offset=w.true_peg_point_offset)
    hole = w.truth().hole_point
    off = np.array([0.006, 0.0, 0.0])
    assert _goto(w, model, hole + off + [0, 0, 0.01], tol=2e-4, vmax=0.08)
    _goto(w, model, hole + off + [0, 0, -0.03], tol=1e-4, vmax=0.10, tmax=2.0)
    assert w.protective_stop and w.truth().protective_stop
    q = w.joint_positions()
    w.command_joint_velocity(np.full(6, 0.5))  # ignored while stopped
    for _ in range(5):
        w.tick()
    assert np.abs(w.joint_positions() - q).max() < 1e-3
    assert "protective stop" in " ".join(w.success().reasons)
    w.reset(1, 1)
    assert not w.protective_stop


def test_scene_settings_are_validated():
    task = Task.from_yaml(TASK)
    data = task.model_dump(mode="json")
    data["scene"]["control_hz"] = 1000.0
    with pytest.raises(ValueError, match="control_hz"):
        Task.model_validate(data)
    data = task.model_dump(mode="json")
    data["scene"]["camera"]["fovy"] = 40  # typo: unknown keys are errors
    with pytest.raises(ValueError):
        Task.model_validate(data)
    shallow = task.model_copy(update={"hole": task.hole.model_copy(update={"length_m": 0.02})})
    with pytest.raises(ValueError, match="depth"):
        open_world(shallow, trial=1)


def test_a_commanded_stop_is_deceleration_bounded_and_a_new_command_resumes(world):
    world.command_joint_velocity(np.full(6, 0.6))
    for _ in range(12):  # 0.6 rad/s at 3 rad/s^2: 0.2 s
        world.tick()
    np.testing.assert_allclose(world.arm.qd_ref, 0.6)
    world.stop(6.0)
    world.tick()
    # one control period at 6 rad/s^2: 0.6 -> 0.4 rad/s, not an instant halt
    np.testing.assert_allclose(world.arm.qd_ref, 0.4, atol=1e-9)
    for _ in range(5):
        world.tick()
    assert np.abs(world.joint_velocities()).max() < 2e-3
    with pytest.raises(ValueError, match="deceleration"):
        world.stop(0.0)
    world.command_joint_velocity(np.full(6, 0.1))
    for _ in range(3):
        world.tick()
    np.testing.assert_allclose(world.arm.qd_ref, 0.1)
    assert world.contact_force_N() == 0.0  # the peg touches nothing at the start


def test_the_watchdog_stops_the_simulated_arm_when_commands_stop(world):
    from qpservo.run.safety import Watchdog, WatchedClock

    dog = Watchdog(world, timeout_s=0.1, deceleration_rad_s2=10.0, now=world.now)
    clock = WatchedClock(world, dog)
    for _ in range(10):
        world.command_joint_velocity(np.full(6, 0.2))
        dog.feed()
        clock.tick()
    assert np.abs(world.joint_velocities()).min() > 0.15
    for _ in range(10):  # the controller went quiet: no command for 0.33 s
        clock.tick()
    assert len(dog.trips) == 1
    assert np.abs(world.joint_velocities()).max() < 5e-3


def test_the_acceleration_limit_is_the_leading_axis_and_keeps_the_direction(world):
    cmd = np.array([1.0, -0.5, 0.25, 0.0, 0.1, -1.0])
    world.command_joint_velocity(cmd)
    world.tick()
    a_dt = world.task.scene.accel_limit_rad_s2 * world.control_period_s
    np.testing.assert_allclose(world.arm.qd_ref, cmd * a_dt, atol=1e-12)  # scaled, not clipped
