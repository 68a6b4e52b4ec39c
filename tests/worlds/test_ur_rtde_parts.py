"""The ur_rtde world's parts against the scripted double: calls, order, bounds, cameras."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from qpservo.model.camera import SIDES, project, relative_error
from qpservo.settings.hardware import HardwareSettings
from qpservo.task.spec import Task
from qpservo.testing.ur_rtde_double import Double, FakeVideoCapture, Script, install
from qpservo.worlds.ur_rtde.cameras import CameraLost, CameraSetupError, StereoVideo
from qpservo.worlds.ur_rtde.clock import WallClock
from qpservo.worlds.ur_rtde.rig import camera_guesses
from qpservo.worlds.ur_rtde.robot import (
    HardwareUnavailable,
    ProtectiveStop,
    RTDEModules,
    URRobot,
    load_rtde,
)
from qpservo.worlds.ur_rtde.world import URWorld, open_world

Q0 = np.array([0.0, -1.9, 1.9, -1.57, -1.57, 0.0])
HW = HardwareSettings(robot_host="192.0.2.10")


def _robot(script: Script | None = None, hw: HardwareSettings = HW) -> tuple[URRobot, Double]:
    d = Double(Q0, script)
    mods = RTDEModules(d.control, d.receive, d.io if hw.gripper.kind == "digital_out" else None)
    return URRobot.connect(mods, hw, acceleration_rad_s2=3.0, period_s=1 / 30), d


def test_connect_then_close_calls_in_order():
    robot, d = _robot()
    robot.close()
    robot.close()  # idempotent
    assert d.log.names() == [
        "control.__init__",
        "receive.__init__",
        "control.setWatchdog",
        "control.zeroFtSensor",
        "control.speedStop",
        "control.stopScript",
        "control.disconnect",
        "receive.disconnect",
    ]
    assert d.log.calls[0][2] == ("192.0.2.10", 500.0)
    assert d.log.calls[2][2] == (10.0,)


def test_no_host_is_a_clear_error():
    with pytest.raises(HardwareUnavailable, match="robot_host"):
        _robot(hw=HardwareSettings())


def test_missing_ur_rtde_names_the_extra(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "rtde_control", None)  # import fails
    with pytest.raises(HardwareUnavailable, match=r"qpservo\[ur\]"):
        load_rtde(with_io=False)


def test_speedj_arguments_and_speed_bound():
    robot, d = _robot()
    robot.command_joint_velocity(np.array([0.1, -0.2, 0.0, 0.0, 0.3, 0.0]))
    fast = np.array([2.0, -1.0, 0.5, 0.0, 0.0, 0.25])
    robot.command_joint_velocity(fast)
    sj = [a for i, m, a in d.log.calls if m == "speedJ"]
    assert sj[0] == ([0.1, -0.2, 0.0, 0.0, 0.3, 0.0], 3.0, pytest.approx(1 / 30))
    sent = np.array(sj[1][0])
    assert np.max(np.abs(sent)) == pytest.approx(HW.max_joint_speed_rad_s)
    assert np.allclose(sent / np.linalg.norm(sent), fast / np.linalg.norm(fast))  # direction
    assert robot.clipped_commands == 1


@pytest.mark.parametrize("bad", [np.full(6, np.nan), np.zeros(5), np.r_[np.zeros(5), np.inf]])
def test_bad_command_stops_and_raises(bad):
    robot, d = _robot()
    with pytest.raises(ValueError, match="6 finite numbers"):
        robot.command_joint_velocity(bad)
    assert d.log.names("control")[-1] == "speedStop"
    assert "speedJ" not in d.log.names("control")


def test_protective_stop_is_reported_as_such():
    robot, d = _robot(Script(protective_after=2))
    robot.joint_positions()
    with pytest.raises(ProtectiveStop, match=r"protective stop \(safety mode 3\)"):
        robot.joint_positions()


def test_refused_speedj_raises():
    from qpservo.worlds.ur_rtde.robot import RTDEFailure

    robot, _ = _robot(Script(speedj_result=False))
    with pytest.raises(RTDEFailure, match="refused"):
        robot.command_joint_velocity(np.zeros(6))


def test_force_is_the_tcp_force_magnitude():
    robot, _ = _robot(Script(force_N=12.5))
    assert robot.contact_force_N() == pytest.approx(12.5)


def test_gripper_digital_output():
    hw = HW.model_copy(update={"gripper": HW.gripper.model_copy(update={"kind": "digital_out",
                                                                        "output": 3})})  # fmt: skip
    robot, d = _robot(hw=hw)
    robot.set_gripper(True)
    robot.set_gripper(False)
    assert [a for i, m, a in d.log.calls if m == "setStandardDigitalOut"] == [(3, True), (3, False)]


# ----------------------------------------------------------------------------- cameras
def _img(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 255, (48, 64, 3), dtype=np.uint8)


def _video(caps: dict, **kw) -> StereoVideo:
    devs = HW.cameras
    return StereoVideo(
        devs,
        (64, 48),
        max_grab_skew_s=kw.pop("skew", 0.02),
        max_grab_time_s=0.5,
        video_capture=lambda src: caps["left" if src == 0 else "right"],
        **kw,
    )


def test_pair_is_grabbed_together_then_retrieved_rgb():
    log: list = []
    caps = {s: FakeVideoCapture(_img(i), log=log) for i, s in enumerate(SIDES)}
    video = _video(caps)
    left, right = video.capture()
    steps = [name for name, _ in log if name in ("grab", "retrieve")]
    assert steps == ["grab", "grab", "retrieve", "retrieve"]
    expect = _img(0).copy()
    expect[0, 0] = (7, 0, 1)  # the double's frame counter, written in BGR
    assert left.dtype == np.uint8 and np.array_equal(left, expect)
    assert not np.array_equal(video.capture()[0], left)  # a new frame, not a repeat
    video.close()
    assert all(c.released for c in caps.values())


def test_failed_grab_is_reported():
    caps = {s: FakeVideoCapture(_img(0), fail_grab_at=2 if s == "right" else None) for s in SIDES}
    video = _video(caps)
    video.capture()
    with pytest.raises(CameraLost, match="'right': grab failed"):
        video.capture()


def test_repeated_timestamp_is_stale_not_repeated():
    caps = {s: FakeVideoCapture(_img(0), repeat_stamp_at=2 if s == "left" else None) for s in SIDES}
    video = _video(caps)
    video.capture()
    with pytest.raises(CameraLost, match="did not advance"):
        video.capture()


def test_grabs_too_far_apart_are_refused():
    t = [0.0]

    def slow():
        t[0] += 0.03  # each grab 30 ms

    caps = {s: FakeVideoCapture(_img(0), grab_delay=slow) for s in SIDES}
    video = _video(caps, now=lambda: t[0])
    with pytest.raises(CameraLost, match="out of sync"):
        video.capture()


def test_camera_setup_errors():
    with pytest.raises(CameraSetupError, match="did not open"):
        _video({s: FakeVideoCapture(_img(0), opened=False) for s in SIDES})
    video = _video({s: FakeVideoCapture(np.zeros((20, 30, 3), np.uint8)) for s in SIDES})
    with pytest.raises(CameraSetupError, match="30x20"):
        video.capture()


# ----------------------------------------------------------------------------- clock, rig
def test_wall_clock_paces_and_counts_overruns():
    t = [100.0]
    slept: list[float] = []

    def sleep(dt):
        slept.append(dt)
        t[0] += dt

    clock = WallClock(0.05, now=lambda: t[0], sleep=sleep)
    t[0] += 0.01  # 10 ms of compute
    assert clock.tick() == pytest.approx(0.05)
    assert slept == [pytest.approx(0.04)]
    t[0] += 0.2  # an overrun: no burst of catch-up ticks
    clock.tick()
    assert clock.overruns == 1 and len(slept) == 1
    t[0] += 0.01
    assert clock.tick() == pytest.approx(0.30)  # one period after the late tick


def test_rig_guess_matches_the_simulated_rig():
    """The default guess is the simulated rig without jitter: checked against MuJoCo's own
    camera matrices (an independent construction). Same pose; the principal points differ
    by MuJoCo's half-pixel convention, nothing else."""
    pytest.importorskip("mujoco")
    from sim.world import open_world as open_sim

    task = Task.from_yaml("tasks/cylinder.yaml")
    world = open_sim(task, seed=0, trial=1, image_size=(320, 240), randomize=False)
    try:
        guess = camera_guesses(task.hardware, task.scene, (320, 240))
        for s in SIDES:
            M = world.true_projection(s)
            assert np.allclose(guess[s].M[2], M[2], atol=1e-9)  # optical axis and depth
            assert relative_error(guess[s].M, M) < 3e-3
            p = np.array([0.12, -0.30, 0.05])
            assert np.linalg.norm(project(guess[s].M, p) - project(M, p)) < 0.75  # [px]
    finally:
        world.close()


def test_rig_guess_from_given_pose():
    hw = HW.model_copy(update={"cameras": {
        "left": HW.cameras["left"].model_copy(update={"position_m": (0.0, -0.8, 0.5),
                                                      "look_at_m": (0.1, -0.3, 0.0),
                                                      "f_px": 500.0}),
        "right": HW.cameras["right"]}})  # fmt: skip
    cam = camera_guesses(hw, Task.from_yaml("tasks/cylinder.yaml").scene, (640, 480))["left"]
    assert np.allclose(cam.center, (0.0, -0.8, 0.5))
    assert np.allclose(project(cam.M, np.array([0.1, -0.3, 0.0])), (320, 240))
    assert cam.K[0, 0] == 500.0


# ----------------------------------------------------------------------------- world
def test_world_watchdog_thread_stops_a_silent_loop(monkeypatch):
    d = Double(Q0)
    install(monkeypatch, d)
    monkeypatch.setattr(cv2, "VideoCapture", lambda src: FakeVideoCapture(_img(0)))
    task = Task.from_yaml("tasks/cylinder.yaml")
    camera = task.scene.camera.model_copy(update={"width": 64, "height": 48})
    scene = task.scene.model_copy(update={"camera": camera})
    task = task.model_copy(update={"hardware": HW, "scene": scene})
    world = open_world(task)
    assert isinstance(world, URWorld)
    try:
        world.command_joint_velocity(np.full(6, 0.1))
        n = len(d.log.calls)
        time.sleep(0.5)  # no command for 5x the watchdog bound
        later = [m for _, m, _ in d.log.calls[n:]]
        assert "speedStop" in later and np.allclose(d.arm.qd, 0.0)
        assert world.watchdog.trips
    finally:
        world.close()
    assert d.log.names("control")[-2:] == ["stopScript", "disconnect"]


def test_dry_run_connects_to_nothing(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "rtde_control", None)  # would fail if imported
    monkeypatch.setattr(cv2, "VideoCapture", None)
    plan = open_world("tasks/cylinder.yaml", dry_run=True).plan()
    for word in ("host", "speedJ", "speedStop", "watchdog", "cameras", "approach", "release"):
        assert word in plan
