"""The safety layer's pieces on a small kinematic robot (no simulator): the stop, the
watchdog (loop-checked and threaded), the signal handler, the contact guard."""

import os
import signal
import time

import numpy as np
import pytest

from qpservo.interfaces import ForceSensing, Robot
from qpservo.run.safety import (
    ContactGuard,
    SafetySettings,
    Terminated,
    Watchdog,
    WatchedClock,
    stop_and_wait,
    stop_robot,
    terminate_on_signals,
)


class AccelRobot:
    """speedj-like joints: the velocity approaches the command at ``accel`` [rad/s^2];
    ``stop(a)`` ramps to zero at ``a``. Advanced by :class:`StepClock`."""

    dof = 3

    def __init__(self, accel: float = 3.0) -> None:
        self.accel = accel
        self.qd = np.zeros(3)
        self.cmd = np.zeros(3)
        self.decel: float | None = None
        self.force = 0.0

    def joint_positions(self):
        return np.zeros(3)

    def joint_velocities(self):
        return self.qd.copy()

    def command_joint_velocity(self, qd):
        self.cmd, self.decel = np.asarray(qd, float), None

    def stop(self, deceleration_rad_s2):
        self.cmd, self.decel = np.zeros(3), deceleration_rad_s2

    def set_gripper(self, closed):
        pass

    def contact_force_N(self):
        return self.force

    def advance(self, dt):
        a = (self.accel if self.decel is None else self.decel) * dt
        self.qd += np.clip(self.cmd - self.qd, -a, a)


class StepClock:
    def __init__(self, robot, period=1 / 30):
        self.robot, self.control_period_s, self.t = robot, period, 0.0

    def now(self):
        return self.t

    def tick(self):
        self.robot.advance(self.control_period_s)
        self.t += self.control_period_s
        return self.t


class NoStopRobot(AccelRobot):
    stop = None  # a robot without a stop(): the layer commands zero instead


def test_the_fake_robot_satisfies_the_protocols():
    assert isinstance(AccelRobot(), Robot) and isinstance(AccelRobot(), ForceSensing)


def test_stop_decelerates_at_the_bound_and_reports_the_time_to_rest():
    robot = AccelRobot(accel=100.0)
    clock = StepClock(robot)
    robot.command_joint_velocity(np.array([1.0, -2.0, 0.5]))
    clock.tick()
    rec = stop_and_wait(robot, clock, "test", SafetySettings(stop_deceleration_rad_s2=10.0))
    assert rec.joint_speed_rad_s == pytest.approx(2.0)
    # 2 rad/s at 10 rad/s^2: 0.2 s, i.e. 6 ticks of 1/30 s
    assert rec.still_after_s == pytest.approx(0.2, abs=1e-9)
    assert rec.residual_speed_rad_s < 1e-3 and np.abs(robot.qd).max() < 1e-12


def test_a_stop_that_cannot_finish_in_time_says_so():
    robot = AccelRobot(accel=100.0)
    clock = StepClock(robot)
    robot.command_joint_velocity(np.array([3.0, 0, 0]))
    clock.tick()
    s = SafetySettings(stop_deceleration_rad_s2=1.0, still_timeout_s=0.5)
    rec = stop_and_wait(robot, clock, "slow", s)
    assert rec.still_after_s is None and rec.residual_speed_rad_s == pytest.approx(2.5, abs=0.04)


def test_a_robot_without_stop_gets_a_zero_command():
    robot = NoStopRobot()
    robot.command_joint_velocity(np.ones(3))
    stop_robot(robot, 10.0)
    assert np.all(robot.cmd == 0)


def test_the_watchdog_stops_a_robot_whose_commands_stop_arriving():
    robot = AccelRobot()
    clock = StepClock(robot)
    dog = Watchdog(robot, timeout_s=0.1, deceleration_rad_s2=10.0, now=clock.now)
    watched = WatchedClock(clock, dog)
    for _ in range(10):  # fed every tick: never trips
        robot.command_joint_velocity(np.full(3, 0.3))
        dog.feed()
        watched.tick()
    assert not dog.trips and np.allclose(robot.qd, 0.3)
    t_last = dog.last_feed
    for _ in range(12):  # no command any more
        watched.tick()
    assert len(dog.trips) == 1
    assert 0.1 < dog.trips[0] - t_last <= 0.1 + clock.control_period_s + 1e-9
    assert np.abs(robot.qd).max() < 1e-12
    robot.command_joint_velocity(np.full(3, 0.3))  # a fresh command re-arms it
    dog.feed()
    watched.tick()
    assert not dog.tripped and robot.qd[0] > 0


def test_the_watchdog_thread_stops_on_wall_time():
    robot = AccelRobot()
    robot.command_joint_velocity(np.ones(3))
    dog = Watchdog(robot, timeout_s=0.05, deceleration_rad_s2=10.0, now=time.monotonic)
    dog.start_thread(0.01)
    try:
        deadline = time.monotonic() + 2.0
        while not dog.trips and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        dog.close()
    assert dog.trips and np.all(robot.cmd == 0) and robot.decel == 10.0


def test_sigterm_raises_terminated_once_and_the_old_handler_comes_back():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(Terminated) as info:
        with terminate_on_signals():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)  # the handler runs here
    assert info.value.exit_code == 143 and "SIGTERM" in str(info.value)
    assert signal.getsignal(signal.SIGTERM) is before


def test_the_contact_guard_limits_per_phase_and_keeps_the_peaks():
    robot = AccelRobot()
    guard = ContactGuard(robot, SafetySettings(contact_limit_N=10, contact_limit_insertion_N=60))
    robot.force = 8.0
    assert guard.check("approach") is None
    robot.force = 12.0
    assert "12.0 N > 10 N" in guard.check("alignment")
    robot.force = 40.0
    assert guard.check("insertion") is None
    robot.force = 500.0
    assert guard.check("release") is None  # the peg's drop, not the robot's force
    assert guard.fields() == {
        "peak_contact_force_N": 40.0,
        "peak_contact_force_before_insertion_N": 12.0,
    }
    blind = ContactGuard(NoStopRobot.__new__(type("R", (), {"dof": 3})), SafetySettings())
    assert blind.check("approach") is None and blind.fields()["peak_contact_force_N"] is None


def test_settings_must_be_positive_and_finite():
    with pytest.raises(ValueError, match="watchdog_timeout_s"):
        SafetySettings(watchdog_timeout_s=float("inf"))
