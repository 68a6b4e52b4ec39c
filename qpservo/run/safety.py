"""The loop's safety layer: every exit stops the arm, a watchdog, signals, a contact guard.

Reusable by any control loop that drives a :class:`~qpservo.interfaces.Robot` (the stereo
episode today, an eye-in-hand loop later). Nothing here knows about the simulator.

* :func:`stop_robot` -- a deceleration-bounded stop through ``Robot.stop`` (UR's
  ``speedStop``/``stopj``), or a zero velocity command for a robot without one.
* :func:`wait_until_still` -- after a stop, let the clock run until the joints are at rest
  (bounded), and say how long it took: the report's evidence that the arm stopped.
* :class:`Watchdog` -- stops the robot when no fresh command arrived within a bound;
  checked by the loop before each clock tick (:class:`WatchedClock`) or from a thread
  (:meth:`Watchdog.start_thread`, for hardware whose clock runs on its own).
* :func:`terminate_on_signals` -- SIGTERM (and any other given signal) raises
  :class:`Terminated` in the main thread, so the loop's normal exit path stops the arm and
  flushes the report; a command line turns it into exit code ``128 + signum`` (143).
* :class:`ContactGuard` -- the robot's contact-force signal (``ForceSensing``) against a
  limit per phase kind; the loop stops and aborts on it.
"""

from __future__ import annotations

import math
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpservo.interfaces import Clock, ForceSensing, Robot


@dataclass(frozen=True)
class SafetySettings:
    """Bounds of the safety layer (SI units)."""

    stop_deceleration_rad_s2: float = 10.0  # joint deceleration of a commanded stop
    watchdog_timeout_s: float = 0.1  # stop when no command arrived for this long [s]
    still_speed_rad_s: float = 5e-3  # joints at rest below this speed [rad/s] (~1 mm/s)
    still_timeout_s: float = 0.5  # how long a stop may take to bring the arm to rest [s]
    contact_limit_N: float = 10.0  # contact force that stops the arm before insertion [N]
    contact_limit_insertion_N: float = 60.0  # ... during insertion (sliding in the hole) [N]

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"SafetySettings.{name} must be positive and finite, got {v}")


class Terminated(BaseException):  # noqa: N818 (like KeyboardInterrupt, not an error)
    """A termination signal arrived (raised by :func:`terminate_on_signals`'s handler)."""

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        super().__init__(f"terminated by {signal.Signals(self.signum).name}")

    @property
    def exit_code(self) -> int:
        """The shell's convention: 128 + the signal number (143 for SIGTERM)."""
        return 128 + self.signum


@contextmanager
def terminate_on_signals(signums: tuple[int, ...] = (signal.SIGTERM,)) -> Iterator[None]:
    """Within the block, each of ``signums`` raises :class:`Terminated` once (repeats are
    ignored while the exit path runs); the previous handlers come back afterwards. Outside
    the main thread (where Python cannot install handlers) the block runs unchanged."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    fired: list[int] = []

    def handler(signum: int, frame: Any) -> None:
        if fired:
            return
        fired.append(signum)
        raise Terminated(signum)

    previous = {s: signal.signal(s, handler) for s in signums}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def stop_robot(robot: Robot, deceleration_rad_s2: float) -> None:
    """Command a stop: ``robot.stop(deceleration)`` when the robot has it, else zero."""
    stop = getattr(robot, "stop", None)
    if callable(stop):
        stop(deceleration_rad_s2)
    else:
        robot.command_joint_velocity(np.zeros(robot.dof))


@dataclass(frozen=True)
class StopRecord:
    """What a stop did: why, when, how fast the arm was, how long it took to rest."""

    reason: str
    time_s: float  # clock time the stop was commanded [s]
    joint_speed_rad_s: float  # largest joint speed when it was commanded [rad/s]
    still_after_s: float | None  # time to rest [s]; None: not at rest within the bound
    residual_speed_rad_s: float  # largest joint speed at the end of the wait [rad/s]

    def as_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _speed(robot: Robot) -> float:
    return float(np.max(np.abs(robot.joint_velocities()))) if robot.dof else 0.0


def wait_until_still(
    robot: Robot, clock: Clock, *, timeout_s: float, speed_tol_rad_s: float
) -> tuple[float | None, float]:
    """Tick ``clock`` until every joint is slower than ``speed_tol_rad_s`` or ``timeout_s``
    passed. Returns (time to rest [s] or None, the last largest joint speed [rad/s])."""
    t0 = clock.now()
    speed = _speed(robot)
    while speed >= speed_tol_rad_s:
        if clock.now() - t0 >= timeout_s:
            return None, speed
        clock.tick()
        speed = _speed(robot)
    return clock.now() - t0, speed


def stop_and_wait(robot: Robot, clock: Clock, reason: str, settings: SafetySettings) -> StopRecord:
    """:func:`stop_robot`, then :func:`wait_until_still`; the record of both."""
    t, speed0 = clock.now(), _speed(robot)
    stop_robot(robot, settings.stop_deceleration_rad_s2)
    still, residual = wait_until_still(
        robot, clock, timeout_s=settings.still_timeout_s, speed_tol_rad_s=settings.still_speed_rad_s
    )
    return StopRecord(reason, t, speed0, still, residual)


def stop_on_exit(robot: Robot, clock: Clock, reason: str, settings: SafetySettings) -> dict:
    """A loop's exit stop: commanded, then waited for (bounded); its record. A broken robot
    or clock must not hide the run's outcome: the stop is commanded again and the error
    recorded."""
    try:
        return stop_and_wait(robot, clock, reason, settings).as_dict()
    except Exception as exc:
        stop_robot(robot, settings.stop_deceleration_rad_s2)
        return {"reason": reason, "error": f"{type(exc).__name__}: {exc}"}


class Watchdog:
    """Stops ``robot`` when :meth:`feed` was not called within ``timeout_s`` of ``now()``.

    ``now``: the time base [s] (the loop's clock, or ``time.monotonic`` on hardware). The
    loop calls :meth:`feed` with every motion command and :meth:`check` before the robot
    runs on (or a thread calls it, :meth:`start_thread`). A trip stops the robot once per
    missing command stream; the next :meth:`feed` re-arms it."""

    def __init__(
        self,
        robot: Robot,
        *,
        timeout_s: float,
        deceleration_rad_s2: float,
        now: Callable[[], float],
    ) -> None:
        if not timeout_s > 0:
            raise ValueError(f"watchdog timeout must be positive, got {timeout_s}")
        self.robot, self.timeout_s, self.deceleration = robot, timeout_s, deceleration_rad_s2
        self.now = now
        self.last_feed = now()
        self.tripped = False
        self.trips: list[float] = []  # times of the trips [s]
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._halt = threading.Event()

    @classmethod
    def of(cls, robot: Robot, safety: SafetySettings, *, now: Callable[[], float]) -> Watchdog:
        """The watchdog a loop runs with: ``safety``'s timeout and stop deceleration."""
        return cls(
            robot,
            timeout_s=safety.watchdog_timeout_s,
            deceleration_rad_s2=safety.stop_deceleration_rad_s2,
            now=now,
        )

    def feed(self) -> None:
        """A fresh command was sent."""
        with self._lock:
            self.last_feed = self.now()
            self.tripped = False

    def check(self) -> bool:
        """Stop the robot if the last command is older than the bound; True on a trip."""
        with self._lock:
            t = self.now()
            if self.tripped or t - self.last_feed <= self.timeout_s + 1e-9:
                return False
            self.tripped = True
            self.trips.append(t)
        stop_robot(self.robot, self.deceleration)
        return True

    def start_thread(self, period_s: float) -> None:
        """Check every ``period_s`` [s] from a daemon thread until :meth:`close`."""

        def loop() -> None:
            while not self._halt.wait(period_s):
                self.check()

        self._thread = threading.Thread(target=loop, name="qpservo-watchdog", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._halt.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None


class BlindHold:
    """A view lost (or stale too long): the arm stopped once (deceleration-bounded), the
    stop held (the watchdog fed: the stop is the command in force) until the views are
    back. ``holds``: one ``{"start_s", "end_s", "views"}`` record a hold, for the report."""

    def __init__(self, robot: Robot, watchdog: Watchdog, *, deceleration_rad_s2: float) -> None:
        self.robot, self.watchdog, self.deceleration = robot, watchdog, deceleration_rad_s2
        self.holds: list[dict] = []
        self._open: dict | None = None

    def hold(self, t: float, views: list[str]) -> None:
        if self._open is None:
            stop_robot(self.robot, self.deceleration)
            self._open = {"start_s": t, "end_s": None, "views": list(views)}
            self.holds.append(self._open)
        self.watchdog.feed()

    def end(self, t: float) -> None:
        if self._open is not None:
            self._open["end_s"] = t
            self._open = None


class WatchedClock:
    """A :class:`~qpservo.interfaces.Clock` that checks a watchdog before each tick, so the
    robot never runs a control period on a command older than the watchdog's bound."""

    def __init__(self, clock: Clock, watchdog: Watchdog) -> None:
        self.clock, self.watchdog = clock, watchdog

    @property
    def control_period_s(self) -> float:
        return self.clock.control_period_s

    def now(self) -> float:
        return self.clock.now()

    def tick(self) -> float:
        self.watchdog.check()
        return self.clock.tick()


class ContactGuard:
    """The robot's contact force against a limit per phase kind; keeps the peaks."""

    def __init__(self, robot: Robot, settings: SafetySettings) -> None:
        self.sensor: ForceSensing | None = robot if isinstance(robot, ForceSensing) else None
        self.settings = settings
        self.peak_N = 0.0
        self.peak_before_insertion_N = 0.0

    def check(self, kind: str) -> str | None:
        """Read the force in a phase of ``kind``; a reason to stop, or None. Forces after
        the release are the peg's, not the robot's, and are not checked."""
        if self.sensor is None or kind == "release":
            return None
        f = float(self.sensor.contact_force_N())
        self.peak_N = max(self.peak_N, f)
        s = self.settings
        if kind == "insertion":
            limit = s.contact_limit_insertion_N
        else:
            self.peak_before_insertion_N = max(self.peak_before_insertion_N, f)
            limit = s.contact_limit_N
        if f > limit:
            return f"contact force {f:.1f} N > {limit:g} N in a {kind} phase"
        return None

    def fields(self) -> dict[str, float | None]:
        if self.sensor is None:
            return {"peak_contact_force_N": None, "peak_contact_force_before_insertion_N": None}
        return {
            "peak_contact_force_N": self.peak_N,
            "peak_contact_force_before_insertion_N": self.peak_before_insertion_N,
        }
