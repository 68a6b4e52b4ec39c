"""The UR3e as a :class:`~qpservo.interfaces.Robot` and
:class:`~qpservo.interfaces.ForceSensing`, over ur_rtde's Python bindings.

Calls used (names and signatures checked against ur_rtde's headers
``include/ur_rtde/rtde_control_interface.h`` / ``rtde_receive_interface.h`` /
``rtde_io_interface.h``, see docs/hardware.md):

* ``RTDEControlInterface(hostname, frequency)``; ``speedJ(qd, acceleration, time)`` (joint
  speeds [rad/s], leading-axis acceleration [rad/s^2]); ``speedStop(a)`` (deceleration of
  the leading axis [rad/s^2] after speedJ); ``setWatchdog(min_frequency)`` /
  ``kickWatchdog()``; ``zeroFtSensor()``; ``stopScript()``; ``disconnect()``;
* ``RTDEReceiveInterface(hostname, frequency)``; ``getActualQ()``, ``getActualQd()``,
  ``getActualTCPForce()`` ([Fx, Fy, Fz, Tx, Ty, Tz] [N, Nm]), ``isProtectiveStopped()``,
  ``isEmergencyStopped()``, ``getSafetyMode()``; ``disconnect()``;
* ``RTDEIOInterface(hostname).setStandardDigitalOut(output_id, level)`` (the gripper, only
  with ``hardware.gripper.kind: digital_out``).

``RTDEControlInterface`` is not thread safe (its header says so): every control call goes
through one lock, because the wall-clock watchdog thread may call ``speedStop``.
"""

from __future__ import annotations

import importlib
import threading
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from qpservo.errors import QPServoError
from qpservo.run.measurement import EpisodeAbort
from qpservo.settings.hardware import HardwareSettings

DOF = 6


class HardwareUnavailable(QPServoError, RuntimeError):
    """The ur_rtde package (or a connection it needs) is not there."""


class RTDEFailure(QPServoError, RuntimeError):
    """ur_rtde refused a command (returned False) or lost the connection."""


class ProtectiveStop(EpisodeAbort):
    """The controller reports a protective or emergency stop: the run ends, as failed."""


@dataclass(frozen=True)
class RTDEModules:
    """The three ur_rtde binding modules (``io`` None when no gripper output is used)."""

    control: Any
    receive: Any
    io: Any | None = None


def load_rtde(*, with_io: bool) -> RTDEModules:
    """Import ``rtde_control`` / ``rtde_receive`` (/ ``rtde_io``) now, with a clear error."""
    try:
        mods: list[ModuleType | None] = [
            importlib.import_module("rtde_control"),
            importlib.import_module("rtde_receive"),
            importlib.import_module("rtde_io") if with_io else None,
        ]
    except ImportError as exc:
        raise HardwareUnavailable(
            f"the ur_rtde world needs the ur-rtde package ({exc}); install it with "
            "pip install 'qpservo[ur]' (or try --dry-run, which connects to nothing)"
        ) from None
    return RTDEModules(*mods)


class URRobot:
    """Joint velocities out through ``speedJ``, state in through RTDE receive.

    ``acceleration_rad_s2``: the speedJ acceleration (leading axis), the same bound the
    controller's one-tick-reach row assumes; ``period_s``: the ``time`` argument of each
    ``speedJ`` (one control period). Commands are validated (shape (6,), finite) and a
    command with a joint faster than ``settings.max_joint_speed_rad_s`` is scaled down as a
    whole (its direction kept, so the QP's equality rows still hold);
    ``clipped_commands`` counts the commands that needed it."""

    def __init__(
        self,
        control: Any,
        receive: Any,
        io: Any | None,
        *,
        settings: HardwareSettings,
        acceleration_rad_s2: float,
        period_s: float,
    ) -> None:
        self.rc, self.rr, self.io = control, receive, io
        self.settings = settings
        self.acceleration = float(acceleration_rad_s2)
        self.period_s = float(period_s)
        self.clipped_commands = 0
        self.closed = False
        self._lock = threading.Lock()

    @classmethod
    def connect(cls, modules: RTDEModules, settings: HardwareSettings, **kw: Any) -> URRobot:
        """Open both interfaces to ``settings.robot_host`` and arm the controller's own
        watchdog; zero the force-torque sensor (the arm must be still)."""
        host = settings.robot_host
        if not host:
            raise HardwareUnavailable(
                "hardware.robot_host is not set in the task file: the UR's IP address"
            )
        f = settings.rtde_frequency_hz
        rc = modules.control.RTDEControlInterface(host, f)
        try:
            rr = modules.receive.RTDEReceiveInterface(host, f)
            io = modules.io.RTDEIOInterface(host) if modules.io is not None else None
        except Exception:
            rc.stopScript()
            rc.disconnect()
            raise
        robot = cls(rc, rr, io, settings=settings, **kw)
        with robot._lock:
            rc.setWatchdog(settings.controller_watchdog_hz)
            rc.zeroFtSensor()
        return robot

    # ---------------------------------------------------------------- Robot
    @property
    def dof(self) -> int:
        return DOF

    def joint_positions(self) -> np.ndarray:
        """Measured joint positions (6,) [rad]; a protective stop raises here first."""
        self.check_safety()
        return _vector(self.rr.getActualQ(), "getActualQ")

    def joint_velocities(self) -> np.ndarray:
        return _vector(self.rr.getActualQd(), "getActualQd")

    def command_joint_velocity(self, qd: np.ndarray) -> None:
        """``speedJ(bounded qd, acceleration, period)``; a bad command stops the arm and
        raises ``ValueError``."""
        qd = np.asarray(qd, dtype=float)
        if qd.shape != (DOF,) or not np.all(np.isfinite(qd)):
            self.stop(self.acceleration)
            raise ValueError(
                f"joint velocity command must be 6 finite numbers [rad/s], got {qd!r}; "
                "the arm was stopped"
            )
        v = self.settings.max_joint_speed_rad_s
        fastest = float(np.max(np.abs(qd)))
        clipped = qd * (v / fastest) if fastest > v else qd
        if fastest > v:
            self.clipped_commands += 1
        with self._lock:
            ok = self.rc.speedJ(clipped.tolist(), self.acceleration, self.period_s)
        if ok is False:
            self.check_safety()
            raise RTDEFailure("speedJ was refused by the controller (connection lost?)")

    def stop(self, deceleration_rad_s2: float) -> None:
        """``speedStop(deceleration)``: every joint decelerates, the leading one at
        ``deceleration_rad_s2`` [rad/s^2]."""
        with self._lock:
            self.rc.speedStop(float(deceleration_rad_s2))

    def set_gripper(self, closed: bool) -> None:
        """Drive the configured digital output; without one (``kind: none``) the peg is
        held as the operator left it and the release is the operator's."""
        g = self.settings.gripper
        if g.kind == "digital_out" and self.io is not None:
            level = g.closed_level if closed else not g.closed_level
            self.io.setStandardDigitalOut(g.output, bool(level))

    # ---------------------------------------------------------------- ForceSensing
    def contact_force_N(self) -> float:
        """The TCP force magnitude ``|(Fx, Fy, Fz)|`` [N] (zeroed at connect)."""
        w = _vector(self.rr.getActualTCPForce(), "getActualTCPForce")
        return float(np.linalg.norm(w[:3]))

    # ---------------------------------------------------------------- safety
    def check_safety(self) -> None:
        """Raise :class:`ProtectiveStop` when the controller reports a protective or
        emergency stop (the safety mode is read only to say which)."""
        if not self.settings.protective_stop_check:
            return
        if self.rr.isProtectiveStopped():
            raise ProtectiveStop(
                f"the UR reports a protective stop (safety mode {self.rr.getSafetyMode()}); "
                "clear it on the teach pendant before the next run"
            )
        if self.rr.isEmergencyStopped():
            raise ProtectiveStop("the UR reports an emergency stop")

    def kick_watchdog(self) -> None:
        """Tell the controller's watchdog the loop is alive (once per control tick)."""
        with self._lock:
            self.rc.kickWatchdog()

    def close(self) -> None:
        """``speedStop``, then ``stopScript`` and both ``disconnect`` calls; each is tried
        even when an earlier one fails, the first failure is raised afterwards."""
        if self.closed:
            return
        self.closed = True
        steps = [
            lambda: self.rc.speedStop(self.settings_deceleration()),
            self.rc.stopScript,
            self.rc.disconnect,
            self.rr.disconnect,
        ]
        first: Exception | None = None
        with self._lock:
            for step in steps:
                try:
                    step()
                except Exception as exc:  # go on: the script must still be stopped
                    first = first or exc
        if first is not None:
            raise first

    def settings_deceleration(self) -> float:
        """Deceleration of the closing ``speedStop`` [rad/s^2] (the safety layer's)."""
        from qpservo.run.safety import SafetySettings

        return SafetySettings().stop_deceleration_rad_s2


def _vector(values: Any, name: str) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    if v.shape != (DOF,) or not np.all(np.isfinite(v)):
        raise RTDEFailure(f"{name}() returned {values!r}, not 6 finite numbers")
    return v
