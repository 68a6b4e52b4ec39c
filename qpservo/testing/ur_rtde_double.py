"""A scripted double of ur_rtde's ``rtde_control`` / ``rtde_receive`` / ``rtde_io`` modules
and of ``cv2.VideoCapture``, for testing the ``ur_rtde`` world without an arm or cameras.

Every call on an interface is recorded in one :class:`CallLog` (interface, method,
arguments), in order. The arm integrates the last ``speedJ`` velocity in wall time (a
``speedStop`` zeroes it), so the loop's wait-until-still sees a stopped arm. Faults are
scripted by call count: ``Script(at={"getActualQ": (12, KeyboardInterrupt())})`` raises on
the 12th call; ``protective_after`` makes ``isProtectiveStopped`` true from that call on.

:func:`install` puts the three modules into ``sys.modules`` (a pytest ``monkeypatch``
undoes it). :class:`FakeVideoCapture` serves real images (BGR, as OpenCV does), each frame
made unique by its index in the corner pixel, with a device timestamp that advances.
"""

from __future__ import annotations

import time
import types
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class CallLog:
    calls: list[tuple[str, str, tuple]] = field(default_factory=list)

    def add(self, iface: str, method: str, args: tuple) -> None:
        self.calls.append((iface, method, args))

    def names(self, iface: str | None = None) -> list[str]:
        """Method names in call order (of one interface, or ``iface.method`` of all)."""
        if iface is None:
            return [f"{i}.{m}" for i, m, _ in self.calls]
        return [m for i, m, _ in self.calls if i == iface]


@dataclass
class Script:
    """Scripted faults: ``at[method] = (n, exception or callable)`` fires on the n-th call
    (1-based); ``protective_after``: call number of ``isProtectiveStopped`` from which it
    returns True; ``force_N``: the TCP force reported; ``speedj_result``: what speedJ returns."""

    at: dict[str, tuple[int, Any]] = field(default_factory=dict)
    protective_after: int | None = None
    force_N: float = 0.0
    speedj_result: bool = True


class _Arm:
    """The shared state of the double: joint positions integrated from the commanded speed."""

    def __init__(self, q0: np.ndarray) -> None:
        self.q, self.qd = np.array(q0, float), np.zeros(6)
        self.t = time.monotonic()

    def advance(self) -> None:
        t = time.monotonic()
        self.q = self.q + self.qd * (t - self.t)
        self.t = t


class Double:
    """The three fake modules over one arm, one log, one script."""

    def __init__(self, q0: np.ndarray, script: Script | None = None) -> None:
        self.log, self.script, self.arm = CallLog(), script or Script(), _Arm(q0)
        self.counts: dict[str, int] = {}
        self.control = types.ModuleType("rtde_control")
        self.receive = types.ModuleType("rtde_receive")
        self.io = types.ModuleType("rtde_io")
        self.control.RTDEControlInterface = self._factory("control", _Control)  # type: ignore[attr-defined]
        self.receive.RTDEReceiveInterface = self._factory("receive", _Receive)  # type: ignore[attr-defined]
        self.io.RTDEIOInterface = self._factory("io", _IO)  # type: ignore[attr-defined]

    def _factory(self, iface: str, cls: type) -> Callable[..., Any]:
        def make(*args: Any) -> Any:
            self.log.add(iface, "__init__", args)
            return cls(self, iface)

        return make

    def call(self, iface: str, method: str, args: tuple) -> None:
        """Record a call and fire its scripted fault."""
        self.log.add(iface, method, args)
        n = self.counts[method] = self.counts.get(method, 0) + 1
        fault = self.script.at.get(method)
        if fault is not None and fault[0] == n:
            action = fault[1]
            if callable(action) and not isinstance(action, BaseException):
                action()
            else:
                raise action


class _Iface:
    def __init__(self, double: Double, iface: str) -> None:
        self.d, self.iface = double, iface

    def _rec(self, method: str, *args: Any) -> None:
        self.d.call(self.iface, method, args)

    def disconnect(self) -> None:
        self._rec("disconnect")


class _Control(_Iface):
    def speedJ(self, qd: list[float], acceleration: float, time: float = 0.0) -> bool:  # noqa: N802
        self._rec("speedJ", list(qd), acceleration, time)
        self.d.arm.advance()
        self.d.arm.qd = np.array(qd, float)
        return self.d.script.speedj_result

    def speedStop(self, a: float = 10.0) -> bool:  # noqa: N802
        self._rec("speedStop", a)
        self.d.arm.advance()
        self.d.arm.qd = np.zeros(6)
        return True

    def servoStop(self, a: float = 10.0) -> bool:  # noqa: N802
        self._rec("servoStop", a)
        return True

    def setWatchdog(self, min_frequency: float = 10.0) -> bool:  # noqa: N802
        self._rec("setWatchdog", min_frequency)
        return True

    def kickWatchdog(self) -> bool:  # noqa: N802
        self._rec("kickWatchdog")
        return True

    def zeroFtSensor(self) -> bool:  # noqa: N802
        self._rec("zeroFtSensor")
        return True

    def stopScript(self) -> None:  # noqa: N802
        self._rec("stopScript")


class _Receive(_Iface):
    def getActualQ(self) -> list[float]:  # noqa: N802
        self._rec("getActualQ")
        self.d.arm.advance()
        return self.d.arm.q.tolist()

    def getActualQd(self) -> list[float]:  # noqa: N802
        self._rec("getActualQd")
        return self.d.arm.qd.tolist()

    def getActualTCPForce(self) -> list[float]:  # noqa: N802
        self._rec("getActualTCPForce")
        return [0.0, 0.0, self.d.script.force_N, 0.0, 0.0, 0.0]

    def isProtectiveStopped(self) -> bool:  # noqa: N802
        self._rec("isProtectiveStopped")
        after = self.d.script.protective_after
        return after is not None and self.d.counts["isProtectiveStopped"] >= after

    def isEmergencyStopped(self) -> bool:  # noqa: N802
        self._rec("isEmergencyStopped")
        return False

    def getSafetyMode(self) -> int:  # noqa: N802
        self._rec("getSafetyMode")
        after = self.d.script.protective_after
        stopped = after is not None and self.d.counts.get("isProtectiveStopped", 0) >= after
        return 3 if stopped else 1  # UR safety modes: 1 normal, 3 protective stop


class _IO(_Iface):
    def setStandardDigitalOut(self, output_id: int, signal_level: bool) -> bool:  # noqa: N802
        self._rec("setStandardDigitalOut", output_id, signal_level)
        return True


def install(monkeypatch: Any, double: Double) -> None:
    """Put the double's modules where ``import rtde_control`` etc. find them."""
    monkeypatch.setitem(__import__("sys").modules, "rtde_control", double.control)
    monkeypatch.setitem(__import__("sys").modules, "rtde_receive", double.receive)
    monkeypatch.setitem(__import__("sys").modules, "rtde_io", double.io)


class FakeVideoCapture:
    """``cv2.VideoCapture`` double over a fixed RGB image (H, W, 3): ``grab`` / ``retrieve``
    / ``get(CAP_PROP_POS_MSEC)`` / ``set`` / ``isOpened`` / ``release``. Frame ``k`` has
    ``k`` written into its corner pixel. ``fail_grab_at``: the grab number (1-based) that
    fails; ``repeat_stamp_at``: the grab whose timestamp does not advance; ``grab_delay``:
    called during each grab (e.g. to advance a fake clock)."""

    def __init__(
        self,
        rgb: np.ndarray,
        *,
        opened: bool = True,
        fail_grab_at: int | None = None,
        repeat_stamp_at: int | None = None,
        grab_delay: Callable[[], None] | None = None,
        log: list[tuple[str, tuple]] | None = None,
    ) -> None:
        self.bgr = np.ascontiguousarray(rgb[..., ::-1])
        self.opened, self.fail_grab_at, self.repeat_stamp_at = opened, fail_grab_at, repeat_stamp_at
        self.grab_delay = grab_delay
        self.log = log if log is not None else []
        self.grabs, self.stamp_ms, self.released = 0, 0.0, False

    def isOpened(self) -> bool:  # noqa: N802
        return self.opened

    def set(self, prop: int, value: float) -> bool:
        self.log.append(("set", (prop, value)))
        return True

    def grab(self) -> bool:
        self.grabs += 1
        self.log.append(("grab", (self.grabs,)))
        if self.grab_delay is not None:
            self.grab_delay()
        if self.grabs == self.fail_grab_at:
            return False
        if self.grabs != self.repeat_stamp_at:
            self.stamp_ms += 1000.0 / 30.0
        return True

    def get(self, prop: int) -> float:
        import cv2

        return self.stamp_ms if prop == cv2.CAP_PROP_POS_MSEC else 0.0

    def retrieve(self) -> tuple[bool, np.ndarray]:
        self.log.append(("retrieve", ()))
        frame = self.bgr.copy()
        frame[0, 0] = (self.grabs % 256, (self.grabs // 256) % 256, 7)
        return True, frame

    def release(self) -> None:
        self.released = True


class VirtualTime:
    """A time source that advances only when the loop waits for its next tick."""

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += max(0.0, dt)


def virtual_time(monkeypatch: Any) -> VirtualTime:
    """Make every ``URWorld`` opened in this test run on a :class:`VirtualTime`, so the
    episode's timing (the 0.5 s infeasibility stop, the time limit) does not depend on how
    loaded the machine is."""
    from qpservo.worlds.ur_rtde.world import URWorld

    vt = VirtualTime()
    defaults = dict(URWorld.__init__.__kwdefaults__ or {}, now=vt.now, sleep=vt.sleep)
    monkeypatch.setattr(URWorld.__init__, "__kwdefaults__", defaults)
    return vt
