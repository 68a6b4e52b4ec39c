"""The loop's stereo frames: one pair after every tick, unless no one will read it.

A tick whose images nothing reads (the peg point dead-reckoned inside the hole, no frame
hook) is not rendered (``every_frame`` turns that off: a wrapped world's injected faults
count frames); the scene's last frame is then captured once at the end, for the pictures.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from qpservo.interfaces import StereoCamera


class FrameStream:
    """``render_s``: the list each capture's duration [s] is appended to (the tick log)."""

    def __init__(self, camera: StereoCamera, render_s: list, *, every_frame: bool = False):
        self.camera, self.render_s, self.every_frame = camera, render_s, every_frame
        self.first: dict[str, np.ndarray] | None = None  # the first pair captured
        self.last: dict[str, np.ndarray] | None = None  # the latest pair captured
        self.skipped = 0  # ticks whose pair was not rendered
        self._stale = False  # ``last`` is older than the last tick

    def capture(self) -> dict[str, np.ndarray]:
        """A fresh pair ``{"left", "right"}``."""
        t0 = time.perf_counter()
        left, right = self.camera.capture()
        self.render_s.append(time.perf_counter() - t0)
        self.last = {"left": left, "right": right}
        self.first = self.first or self.last
        self._stale = False
        return self.last

    def next(self, needed: bool) -> Any:
        """This tick's pair: captured when ``needed`` (or ``every_frame``), else the last
        one, unread."""
        if needed or self.every_frame or self.last is None:
            return self.capture()
        self.skipped += 1
        self._stale = True
        return self.last

    def unread_tick(self) -> None:
        """A tick passed without a capture (the release phase with nothing watching)."""
        self._stale = self._stale or not self.every_frame

    def refresh_at_end(self) -> None:
        """The scene's last frame for the pictures, if ticks went unrendered; a lost camera
        here must not hide the run's outcome."""
        if self._stale:
            try:
                self.capture()
            except Exception:  # noqa: BLE001 (the report matters more than the picture)
                pass
