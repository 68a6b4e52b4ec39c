"""The hole is measured, not remembered: camera motion seen in the static reference.

The hole does not move, so its image point can move only when a camera does (a bumped
tripod, a loose mount). The tracker measures the hole point again in every frame where it
is visible; :class:`HoleMonitor` compares each measurement with the point the loop uses.
A shift larger than ``moved_px`` in ``confirm_frames`` consecutive measurements of a view
is a camera motion: the loop adopts the new hole point, re-opens that camera's estimate
(:meth:`~qpservo.model.estimator.ProjectionEstimator.reopen`) and the report names the
camera, when, and by how much (:class:`CameraMotion`). Measurement noise of the hole point
in the simulator is below 0.3 px (320x240, the whole episode), a 1 deg pan moves it ~5 px
at 320x240 (11.5 px at 640x480).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraMotion:
    view: str
    time_s: float  # when it was confirmed [s]
    phase: str
    shift_px: tuple[float, float]  # hole point shift (du, dv) [px]

    @property
    def magnitude_px(self) -> float:
        return float(np.hypot(*self.shift_px))

    def as_dict(self) -> dict:
        return {
            "view": self.view,
            "time_s": self.time_s,
            "phase": self.phase,
            "shift_px": list(self.shift_px),
            "magnitude_px": self.magnitude_px,
        }


class HoleMonitor:
    """Camera motion from the hole point's measurements (see the module docstring).

    ``y_hole``: the loop's hole points ``{side: (2,)}`` [px], updated in place on a motion."""

    def __init__(
        self, y_hole: dict[str, np.ndarray], *, moved_px: float = 2.0, confirm_frames: int = 3
    ) -> None:
        if not moved_px > 0 or confirm_frames < 1:
            raise ValueError("moved_px must be positive and confirm_frames at least 1")
        self.y_hole, self.moved_px, self.confirm = y_hole, float(moved_px), int(confirm_frames)
        self._streak: dict[str, list[np.ndarray]] = {s: [] for s in y_hole}
        self.events: list[CameraMotion] = []

    def update(
        self, t: float, phase: str, measured: Mapping[str, np.ndarray]
    ) -> list[CameraMotion]:
        """Fold in this frame's hole measurements ``{side: (2,)}`` (views where the hole was
        measured); the camera motions confirmed now (the loop's points already moved)."""
        new = []
        for side, y in measured.items():
            y = np.asarray(y, float)[:2]
            streak = self._streak[side]
            if np.hypot(*(y - self.y_hole[side])) <= self.moved_px:
                streak.clear()
                continue
            streak.append(y)
            if len(streak) < self.confirm:
                continue
            y_new = np.mean(streak, axis=0)
            d = y_new - self.y_hole[side]
            self.y_hole[side] = y_new
            streak.clear()
            ev = CameraMotion(side, float(t), phase, (float(d[0]), float(d[1])))
            self.events.append(ev)
            new.append(ev)
        return new

    def summary(self) -> str:
        return "; ".join(
            f"the {e.view} camera moved ({e.magnitude_px:.1f} px at the hole, t={e.time_s:.2f}s)"
            for e in self.events
        )
