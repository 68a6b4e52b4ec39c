"""The real cell as one world backend: :class:`URWorld`, entry point ``qpservo.worlds:ur_rtde``.

It is the ``Robot`` (+ ``ForceSensing``), the ``StereoCamera`` and the ``Clock`` of the
episode loop, like ``sim.World``, and has no ground truth (no ``Scoring``: the runner
scores nothing). The safety layer is the loop's own (every exit stops the arm through
``stop()`` = ``speedStop``, the per-tick watchdog, the contact guard on
``contact_force_N``); on top of it, for hardware whose clock runs on its own:

* a wall-clock :class:`~qpservo.run.safety.Watchdog` thread, from the first ``speedJ`` on:
  no command (``speedJ`` or a stop) for ``watchdog_timeout_s`` of wall time ->
  ``speedStop`` from the thread, even when the loop hangs inside perception;
* the controller's own watchdog (``setWatchdog``, kicked every tick): a killed process
  (SIGKILL) or a lost network stops the arm on the control box;
* a protective or emergency stop read every tick ends the run (``ProtectiveStop``).

``close()`` ends the watchdog thread, then ``speedStop``, ``stopScript``, ``disconnect``,
then releases the cameras.
"""

from __future__ import annotations

import importlib.util
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from qpservo.interfaces import CameraGuess
from qpservo.run.safety import SafetySettings, Watchdog
from qpservo.worlds.ur_rtde.cameras import StereoVideo
from qpservo.worlds.ur_rtde.clock import WallClock
from qpservo.worlds.ur_rtde.rig import projection_guesses
from qpservo.worlds.ur_rtde.robot import RTDEModules, URRobot, load_rtde


def default_urdf() -> Path:
    """The package's UR3e description (``sim/assets/ur3e.urdf``, the file the simulator and
    the controller share), located without importing ``sim``."""
    spec = importlib.util.find_spec("sim")
    roots = list(spec.submodule_search_locations or []) if spec is not None else []
    for root in roots:
        path = Path(root) / "assets" / "ur3e.urdf"
        if path.is_file():
            return path
    raise FileNotFoundError(
        "no UR3e description found (sim/assets/ur3e.urdf); set hardware.urdf in the task file"
    )


def image_size_of(task: Any, image_size: tuple[int, int] | None) -> tuple[int, int]:
    cam = task.scene.camera
    return tuple(image_size) if image_size is not None else (cam.width, cam.height)  # type: ignore[return-value]


class URWorld:
    """A connected UR3e and two cameras (see the module docstring).

    ``modules``: the ur_rtde binding modules (default: imported now, :func:`load_rtde`);
    ``video_capture``: the camera factory (default ``cv2.VideoCapture``); ``now`` /
    ``sleep``: the wall clock (tests pass a fake one)."""

    def __init__(
        self,
        task: Any,
        *,
        image_size: tuple[int, int] | None = None,
        modules: RTDEModules | None = None,
        video_capture: Callable[[Any], Any] | None = None,
        now: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        safety: SafetySettings | None = None,
    ) -> None:
        hw = task.hardware
        self.task, self.hw = task, hw
        self.safety = safety or SafetySettings()
        self._size = image_size_of(task, image_size)
        self.urdf_path = Path(hw.urdf) if hw.urdf else default_urdf()
        self.peg_point_offset_guess = tuple(hw.peg_point_offset_m)
        period = 1.0 / hw.control_hz
        mods = modules or load_rtde(with_io=hw.gripper.kind == "digital_out")
        self.cameras = StereoVideo(
            hw.cameras,
            self._size,
            max_grab_skew_s=hw.max_grab_skew_s,
            max_grab_time_s=hw.max_grab_time_s,
            video_capture=video_capture,
            now=now,
        )
        try:
            self.robot = URRobot.connect(
                mods, hw, acceleration_rad_s2=task.scene.accel_limit_rad_s2, period_s=period
            )
        except Exception:
            self.cameras.close()
            raise
        self.clock = WallClock(period, now=now, sleep=sleep)
        self.watchdog = Watchdog.of(self.robot, self.safety, now=now)
        self._watching = False  # the thread starts with the first command stream

    # ---------------------------------------------------------------- WorldBackend
    @property
    def image_size(self) -> tuple[int, int]:
        return self._size

    def initial_camera_guess(self, *, seed: int, guess: CameraGuess) -> dict[str, np.ndarray]:
        """The task file's rough cameras (:mod:`.rig`). ``seed`` and ``guess`` do not apply:
        the guess is as wrong as the user's tape measure, not a drawn perturbation."""
        return projection_guesses(self.hw, self.task.scene, self._size)

    def close(self) -> None:
        self.watchdog.close()
        try:
            self.robot.close()
        finally:
            self.cameras.close()

    # ---------------------------------------------------------------- Robot
    @property
    def dof(self) -> int:
        return self.robot.dof

    def joint_positions(self) -> np.ndarray:
        return self.robot.joint_positions()

    def joint_velocities(self) -> np.ndarray:
        return self.robot.joint_velocities()

    def command_joint_velocity(self, qd: np.ndarray) -> None:
        self.robot.command_joint_velocity(qd)
        self.watchdog.feed()
        if not self._watching:  # guard the command stream from its first command on
            self._watching = True
            self.watchdog.start_thread(self.safety.watchdog_timeout_s / 4)

    def stop(self, deceleration_rad_s2: float) -> None:
        self.robot.stop(deceleration_rad_s2)
        self.watchdog.feed()  # the stop is the command in force

    def set_gripper(self, closed: bool) -> None:
        self.robot.set_gripper(closed)

    def contact_force_N(self) -> float:
        return self.robot.contact_force_N()

    # ---------------------------------------------------------------- StereoCamera
    def capture(self) -> tuple[np.ndarray, np.ndarray]:
        return self.cameras.capture()

    # ---------------------------------------------------------------- Clock
    @property
    def control_period_s(self) -> float:
        return self.clock.control_period_s

    def now(self) -> float:
        return self.clock.now()

    def tick(self) -> float:
        self.robot.kick_watchdog()
        return self.clock.tick()


class DryRun:
    """What ``open_world(..., dry_run=True)`` returns: connects to nothing; :meth:`plan`."""

    def __init__(self, task: Any, image_size: tuple[int, int] | None) -> None:
        self.task, self._size = task, image_size_of(task, image_size)

    def plan(self) -> str:
        from qpservo.worlds.ur_rtde.plan import plan_text

        return plan_text(self.task, self._size)

    def close(self) -> None:
        pass


def open_world(
    task: Any,
    *,
    seed: int = 0,
    trial: int | None = None,
    image_size: tuple[int, int] | None = None,
    dry_run: bool = False,
    **kw: Any,
) -> URWorld | DryRun:
    """Entry point ``qpservo.worlds:ur_rtde``. ``task``: a ``Task`` or a YAML path.
    ``seed`` / ``trial`` do not apply to a real cell (the arm starts where it stands)."""
    if isinstance(task, str | Path):
        from qpservo.task.spec import Task

        task = Task.from_yaml(task)
    if dry_run:
        return DryRun(task, image_size)
    return URWorld(task, image_size=image_size, **kw)
