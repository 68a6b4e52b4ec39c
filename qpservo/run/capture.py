"""The loop's stereo frames: one pair after every tick, unless no one will read it.

A tick whose images nothing reads (the peg point dead-reckoned inside the hole, no frame
hook) is not rendered (``every_frame`` turns that off: a wrapped world's injected faults
count frames); the scene's last frame is then captured once at the end, for the pictures.
A tick whose reader says which regions it reads (the tracker's ``read_regions``) reads only
those, when the camera can (:class:`~qpservo.interfaces.RegionCamera`; not with
``every_frame``: injected faults wrap the whole-frame capture).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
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
        self.region_views = 0  # views read out as a region
        self.region_fraction: list[float] = []  # each region view's share of the image
        self._stale = False  # ``last`` is older than the last tick
        self._partial = False  # ``last`` was read out as regions (0 outside them)

    def capture(self, regions: Mapping[str, Any] | None = None) -> dict[str, np.ndarray]:
        """A fresh pair ``{"left", "right"}``; ``regions``: ``{side: box or None}`` to read
        out only those boxes, when the camera can and ``every_frame`` is off."""
        read = getattr(self.camera, "capture_regions", None)
        if not regions or self.every_frame or read is None or not any(regions.values()):
            regions = None
        t0 = time.perf_counter()
        left, right = self.camera.capture() if regions is None or read is None else read(regions)
        self.render_s.append(time.perf_counter() - t0)
        self.last = {"left": left, "right": right}
        for box in (regions or {}).values():
            if box is not None:
                self.region_views += 1
                self.region_fraction.append(
                    (box[2] - box[0]) * (box[3] - box[1]) / left[..., 0].size
                )
        self.first = self.first or self.last
        self._stale, self._partial = False, regions is not None
        return self.last

    def next(self, needed: bool, regions: Mapping[str, Any] | None = None) -> Any:
        """This tick's pair: captured when ``needed`` (or ``every_frame``; ``regions`` as
        :meth:`capture`'s), else the last one, unread."""
        if needed or self.every_frame or self.last is None:
            return self.capture(regions if needed else None)
        self.skipped += 1
        self._stale = True
        return self.last

    def unread_tick(self) -> None:
        """A tick passed without a capture (the release phase with nothing watching)."""
        self._stale = self._stale or not self.every_frame

    def refresh_at_end(self) -> None:
        """The scene's last frame, whole, for the pictures, if ticks went unrendered or the
        last frame was read as regions; a lost camera here must not hide the run's outcome."""
        if self._stale or self._partial:
            try:
                self.capture()
            except Exception:  # noqa: BLE001 (the report matters more than the picture)
                pass

    def fields(self) -> dict[str, Any]:
        """The report's figures of the stream: ticks not rendered, views read as regions and
        their mean share of the image (1.0: none)."""
        frac = self.region_fraction
        return {
            "frames_skipped": self.skipped,
            "region_views": self.region_views,
            "region_fraction_mean": float(np.mean(frac)) if frac else 1.0,
        }
