"""The episode's peg measurement: tracked while visible, dead-reckoned inside the hole.

Per tick :meth:`PegMeasurement.measure` returns the peg point per view. While tracked, it is
the tracker's point. A frame that repeats an earlier one while the arm moved (stale, see
:class:`~qpservo.run.frames.FrameGate`) is not given to the tracker; the views hold their
last points and the tick is marked not fresh (the estimator does not learn from it). A view
the tracker lost holds its last point and is not fresh either. :attr:`PegMeasurement.blind`
names the views lost this tick, or stale for more than ``max_stale_frames`` in a row: the
loop stops the arm while it is not empty and resumes when the views are back. More than
``max_lost_frames`` in a row abort the episode. Once the peg's bottom is about to disappear
into the opening (insertion, within ``occlusion_guard_px`` of the hole point), the point is
dead-reckoned from the cameras in use and the robot's kinematics, anchored at the last
measurement; the estimator does not learn from these (its own prediction).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from qpservo.errors import QPServoError
from qpservo.model.camera import SIDES, project
from qpservo.run.frames import FrameGate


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
        max_stale_frames: int = 3,
        gate: FrameGate | None = None,
    ) -> None:
        self.tracker = tracker
        self.last: dict[str, np.ndarray] = {s: np.asarray(first[s], float)[:2] for s in SIDES}
        self.y_hole = y_hole
        self.max_lost_frames = max_lost_frames
        self.occlusion_guard_px = occlusion_guard_px
        self.max_stale_frames = max_stale_frames
        self.gate = gate or FrameGate()
        self.lost = {s: 0 for s in SIDES}  # consecutive frames without a measurement
        self.stale = {s: 0 for s in SIDES}  # consecutive stale frames
        self.fresh = {s: True for s in SIDES}  # this tick's point is a new measurement
        self.blind: tuple[str, ...] = ()  # views lost, or stale too long, this tick
        self.lost_frames = 0  # (view, frame) pairs lost so far
        #: the hole point measured this tick by the tracker, {side: (2,)} (may be empty)
        self.hole_measured: dict[str, np.ndarray] = {}
        self.anchor: dict[str, np.ndarray] | None = None  # dead-reckoning offsets [px]
        self.perception_s: list[float] = []  # time spent in the tracker per frame [s]

    @property
    def dead_reckoning(self) -> bool:
        return self.anchor is not None

    def read_regions(self, *, motion_px: float) -> dict | None:
        """The boxes of the next frame the tracker will read (its ``read_regions``), or None:
        whole frames (a tracker that does not say, or dead reckoning: nothing is read)."""
        read = getattr(self.tracker, "read_regions", None)
        if self.anchor is not None or not callable(read):
            return None
        return read(motion_px=motion_px)

    def camera_moved(self, view: str, shift_px: np.ndarray) -> None:
        """A camera moved by ``shift_px`` (2,) at the hole: the tracker's static hole (if it
        keeps one) and, while dead-reckoning, the anchor move with it."""
        moved = getattr(self.tracker, "camera_moved", None)
        if callable(moved):
            moved(view, shift_px)
        if self.anchor is not None:
            self.anchor[view] = self.anchor[view] + shift_px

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
        self.hole_measured = {}
        if self.anchor is not None:
            out = {s: project(Ms[s], p) + self.anchor[s] for s in SIDES}
            # the estimate's own prediction, not a measurement: nothing to learn from
            self.fresh, self.blind = {s: False for s in SIDES}, ()
        else:
            stale = self.gate.stale(images, p)
            out = self._held(stale) if any(stale.values()) else self._track(images)
        self.last = out
        return out

    def _held(self, stale: Mapping[str, bool]) -> dict[str, np.ndarray]:
        """A stale frame: not tracked, every view holds its point and learns nothing."""
        for s in SIDES:
            self.stale[s] = self.stale[s] + 1 if stale[s] else 0
            self._check_abort(s, self.stale[s], "stale (repeated) frames")
        self.fresh = {s: False for s in SIDES}
        self.blind = tuple(s for s in SIDES if self.stale[s] > self.max_stale_frames)
        return dict(self.last)

    def _track(self, images: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        t0 = time.perf_counter()
        meas = self.tracker.update(images)
        self.perception_s.append(time.perf_counter() - t0)
        self.hole_measured = dict(getattr(self.tracker, "hole", None) or {})
        out, blind = {}, []
        for s in SIDES:
            self.stale[s] = 0
            y = meas.get(s)
            if y is None:
                self.lost[s] += 1
                self.lost_frames += 1
                self._check_abort(s, self.lost[s], "frames without the peg point")
                y = self.last[s]  # held, not learned from; the loop stops the arm
                blind.append(s)
            else:
                self.lost[s] = 0
            self.fresh[s] = y is not self.last[s]
            out[s] = np.asarray(y, float)[:2]
        self.blind = tuple(blind)
        return out

    def _check_abort(self, side: str, count: int, what: str) -> None:
        if count > self.max_lost_frames:
            raise EpisodeAbort(
                f"tracking of the peg point lost in the {side} view: {count} {what} in a row"
                f" (more than {self.max_lost_frames})"
            )
