"""The episode's tracker: the peg every frame, the static hole measured on a schedule.

:class:`EpisodeTracker` wraps ``perception.tracking.StereoTracker`` for the loop. The peg
point is tracked and re-measured every frame, exactly as by ``StereoTracker.update``. The
hole's point feeds only the camera-motion check (:mod:`qpservo.run.hole`; the loop's hole
point is the selection's). The hole is static, so its full semantic measurement (two
segmentations and the rim fit, ~4 ms a view at 640x480) runs every ``hole_every``-th frame,
and at once on any frame where something may have moved: its cheap LK step (run every
frame) moved it by more than ``alert_px``, LK lost it, or its last measurement was more than
``alert_px`` from the loop's hole point (so a moved camera's confirmation frames are all
measured, as before), or it failed. A frame without the measurement reports the last
measured point (within ``alert_px`` of the loop's, so the camera-motion check sees no
change, and the peg-step detector knows the hole is in view, as it would with a new one).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from relations.names import VIEWS

#: the full hole measurement on every this many frames when nothing moved
HOLE_EVERY = 3
#: LK motion or distance from the loop's hole point that triggers the measurement [px]
ALERT_PX = 1.0


class EpisodeTracker:
    """``update(images)`` -> ``{side: (2,) or None}`` (the peg point; None: lost).

    ``hole``: ``{side: (2,)}``, the hole point of the views where it is in view this frame
    (measured again, or its last measurement carried on the schedule).
    ``hole_measurements``: how many (view, frame) hole measurements ran."""

    def __init__(
        self,
        task: Any,
        selection: Any,
        images: Any,
        *,
        hole_every: int = HOLE_EVERY,
        alert_px: float = ALERT_PX,
    ) -> None:
        from qpservo.perception.tracking import StereoTracker

        if hole_every < 1 or not alert_px > 0:
            raise ValueError(
                f"hole_every must be >= 1 and alert_px > 0, got {hole_every}, {alert_px}"
            )
        self.tracker = StereoTracker(task, selection, images)
        self.hole: dict[str, np.ndarray] = {}
        self.hole_every, self.alert_px = int(hole_every), float(alert_px)
        #: the loop's hole point per view (moved with a detected camera motion)
        self.reference = {s: np.asarray(selection.point("hole", s), float)[:2] for s in VIEWS}
        self._alert = {s: True for s in VIEWS}  # the first frame is measured
        self._carried: dict[str, np.ndarray] = {}  # views whose measurement was carried
        self._measuring: set[str] = set()  # views whose hole is measured this frame
        self.hole_measurements = 0
        self.tracker.hole_gate = self._gate

    def camera_moved(self, side: str, shift_px: np.ndarray) -> None:
        """A camera moved by about ``shift_px`` (2,) at the hole: what the tracker keeps of
        the static hole (its rim, its plane's homography, the reference) moves with it."""

        tr = self.tracker
        self.reference[side] = self.reference[side] + shift_px
        last = tr.uv[side]["hole"]  # the last measurement: still far from the new reference?
        self._alert[side] = float(np.hypot(*(last - self.reference[side]))) > self.alert_px
        rim = tr.rims.get(side)
        if rim is not None:
            tr.rims[side] = rim + shift_px
        plane = tr.planes.get(side)
        if plane is not None and plane.homography is not None:
            T = np.eye(3)
            T[:2, 2] = shift_px
            hz = plane.horizon
            hz = None if hz is None else np.linalg.inv(T).T @ hz
            tr.planes[side] = replace(plane, homography=T @ plane.homography, horizon=hz)

    def relative_yaw(self) -> float | None:
        """The peg's yaw relative to the opening this frame [rad] (``perception.yaw``), or
        None (a cylinder, or the bottom face not measured)."""
        from qpservo.perception.yaw import stereo_yaw

        t = self.tracker
        faces = {s: t.peg_face(s) for s in VIEWS}
        return stereo_yaw(faces, t.planes, t.task.peg.shape)

    def read_regions(self, *, motion_px: float) -> dict | None:
        """The boxes of the next frame the tracker reads (``StereoTracker.read_regions``)."""
        return self.tracker.read_regions(motion_px=motion_px)

    def update(self, images: Any) -> dict[str, np.ndarray | None]:
        self._carried, self._measuring = {}, set()
        states = self.tracker.update(images)
        for v in self._measuring:  # measured this frame: still away from the loop's point?
            st = states[v]["hole"]
            far = float(np.hypot(*(st.uv - self.reference[v]))) > self.alert_px
            self._alert[v] = st.status != "reanchored" or far
        measured = [s for s in VIEWS if states[s]["hole"].status == "reanchored"]
        self.hole = {s: states[s]["hole"].uv.copy() for s in measured} | self._carried
        return {
            s: None if states[s]["peg"].status == "lost" else states[s]["peg"].uv for s in VIEWS
        }

    def _gate(self, v: str, held: np.ndarray, pred: np.ndarray | None) -> bool:
        """``StereoTracker.hole_gate``: measure the hole this frame? (module docstring)"""
        moved = pred is None or float(np.hypot(*(pred - held))) > self.alert_px
        if not (moved or self._alert[v] or self.tracker.frames % self.hole_every == 0):
            self._carried[v] = held
            return False
        self.hole_measurements += 1
        self._measuring.add(v)
        return True


def with_measured_yaw(goal: Any, kind: str, tracker: Any, *, enabled: bool) -> Any:
    """The goal with this frame's measured yaw (``controller.yaw_servo`` on, a tracker that
    measures it -- a polygonal peg --, a servoed phase whose goal does not hold the yaw),
    else the goal unchanged."""
    yaw_of = getattr(tracker, "relative_yaw", None)
    if not enabled or yaw_of is None or goal.hold_yaw:
        return goal
    if kind not in ("approach", "alignment", "insertion"):
        return goal
    yaw = yaw_of()
    return goal if yaw is None else replace(goal, yaw_rad=yaw)
