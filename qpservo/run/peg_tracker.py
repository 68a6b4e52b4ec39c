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
        self.hole_measurements = 0

    def camera_moved(self, side: str, shift_px: np.ndarray) -> None:
        """A camera moved by about ``shift_px`` (2,) at the hole: what the tracker keeps of
        the static hole (its rim, its plane's homography, the reference) moves with it."""
        from dataclasses import replace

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

    def update(self, images: Any) -> dict[str, np.ndarray | None]:
        self._carried = {}
        states = self._states(images)
        measured = [s for s in VIEWS if states[s]["hole"].status == "reanchored"]
        self.hole = {s: states[s]["hole"].uv.copy() for s in measured} | self._carried
        return {
            s: None if states[s]["peg"].status == "lost" else states[s]["peg"].uv for s in VIEWS
        }

    def _states(self, images: Any) -> dict[str, dict[str, Any]]:
        """``StereoTracker.update`` with the hole's measurement on its schedule."""
        from qpservo.perception.tracking import to_gray

        tr = self.tracker
        if tr.mode != "reanchor":  # LK mode never re-measures the hole
            return tr.update(images)
        out: dict[str, dict[str, Any]] = {}
        for v in VIEWS:
            gray = to_gray(images[v])
            out[v] = {
                "peg": tr._update_one(v, "peg", images[v], gray),
                "hole": self._hole(v, images[v], gray),
            }
            tr.prev[v] = gray
        tr.frames += 1
        tr.last = out
        return out

    def _hole(self, v: str, image: np.ndarray, gray: np.ndarray) -> Any:
        from qpservo.perception.tracking import TrackState

        tr = self.tracker
        held = tr.uv[v]["hole"].copy()
        pred, state = tr._lk_step(v, "hole", gray)
        moved = pred is None or float(np.hypot(*(pred - held))) > self.alert_px
        if not (moved or self._alert[v] or tr.frames % self.hole_every == 0):
            self._carried[v] = held
            msg = f"static hole: measured every {self.hole_every} frames, held"
            return TrackState(v, "hole", held, "held", state.fb_error_px, state.n_support, msg)
        self.hole_measurements += 1
        st = tr._reanchor(v, "hole", image, pred, state)
        self._alert[v] = (
            st.status != "reanchored"
            or float(np.hypot(*(st.uv - self.reference[v]))) > self.alert_px
        )
        return st
