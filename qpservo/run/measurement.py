"""The episode's peg measurement: tracked while visible, dead-reckoned inside the hole.

Per tick :meth:`PegMeasurement.measure` returns the peg point per view. While tracked, it is
the tracker's point; a view lost for a frame holds its last point, and more than
``max_lost_frames`` in a row aborts the episode. Once the peg's bottom is about to
disappear into the opening (insertion, within ``occlusion_guard_px`` of the hole point),
the point is dead-reckoned from the cameras in use and the robot's kinematics, anchored
at the last measurement.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from qpservo.errors import QPServoError
from qpservo.model.camera import SIDES, project


class EpisodeAbort(QPServoError, RuntimeError):
    """The loop cannot go on (tracking lost, infeasible with on_infeasible='stop', ...)."""


class PegTracker(Protocol):
    """``update(images) -> {side: (2,) or None}`` (None: lost this frame)."""

    def update(self, images: Mapping[str, np.ndarray]) -> Mapping[str, Any]: ...


class PegMeasurement:
    """The peg point per view for the loop (see the module docstring)."""

    def __init__(
        self,
        tracker: PegTracker,
        first: Mapping[str, np.ndarray],
        y_hole: Mapping[str, np.ndarray],
        *,
        max_lost_frames: int,
        occlusion_guard_px: float,
    ) -> None:
        self.tracker = tracker
        self.last: dict[str, np.ndarray] = {s: np.asarray(first[s], float)[:2] for s in SIDES}
        self.y_hole = y_hole
        self.max_lost_frames = max_lost_frames
        self.occlusion_guard_px = occlusion_guard_px
        self.lost = {s: 0 for s in SIDES}  # consecutive frames without a measurement
        self.anchor: dict[str, np.ndarray] | None = None  # dead-reckoning offsets [px]
        self.perception_s: list[float] = []  # time spent in the tracker per frame [s]

    @property
    def dead_reckoning(self) -> bool:
        return self.anchor is not None

    def measure(
        self,
        images: Mapping[str, np.ndarray],
        p: np.ndarray,
        kind: str,
        Ms: Mapping[str, np.ndarray],
    ) -> dict[str, np.ndarray]:
        """The peg point ``{side: (2,)}`` [px] this tick; ``p`` (3,) the kinematic point,
        ``kind`` the phase kind, ``Ms`` the matrices in use."""
        if kind in ("insertion", "release") and self.anchor is None:
            gap = min(self.y_hole[s][1] - self.last[s][1] for s in SIDES)
            if gap < self.occlusion_guard_px or kind == "release":
                self.anchor = {s: self.last[s] - project(Ms[s], p) for s in SIDES}
        if self.anchor is not None:
            out = {s: project(Ms[s], p) + self.anchor[s] for s in SIDES}
        else:
            out = self._track(images)
        self.last = out
        return out

    def _track(self, images: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        t0 = time.perf_counter()
        meas = self.tracker.update(images)
        self.perception_s.append(time.perf_counter() - t0)
        out = {}
        for s in SIDES:
            y = meas.get(s)
            if y is None:
                self.lost[s] += 1
                if self.lost[s] > self.max_lost_frames:
                    raise EpisodeAbort(
                        f"tracking of the peg point lost in the {s} view for {self.lost[s]} frames"
                    )
                y = self.last[s]  # hold the last measurement for a few frames
            else:
                self.lost[s] = 0
            out[s] = np.asarray(y, float)[:2]
        return out
