"""A :class:`~qpservo.interfaces.Clock` in wall time: one tick per control period.

``tick()`` sleeps until the next deadline (``t0 + k * period``); a tick that starts late
(the loop's compute overran the period) does not try to catch up with a burst of short
ticks: the schedule restarts from now and the overrun is counted (``overruns``), so the
arm never gets commands faster than the control rate.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class WallClock:
    def __init__(
        self,
        period_s: float,
        *,
        now: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not period_s > 0:
            raise ValueError(f"control period must be positive, got {period_s}")
        self._period = float(period_s)
        self._now, self._sleep = now, sleep
        self._t0 = now()
        self._next = self._t0 + self._period
        self.overruns = 0
        self.ticks = 0

    @property
    def control_period_s(self) -> float:
        return self._period

    def now(self) -> float:
        """Wall time since the clock was made [s]."""
        return self._now() - self._t0

    def tick(self) -> float:
        wait = self._next - self._now()
        if wait > 0:
            self._sleep(wait)
            self._next += self._period
        else:
            self.overruns += 1
            self._next = self._now() + self._period
        self.ticks += 1
        return self.now()
