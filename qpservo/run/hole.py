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

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpservo.model.camera import SIDES, project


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

    def adopt(self, ev: CameraMotion) -> None:
        """A motion found another way (:class:`PegStepDetector`): move the hole point."""
        self.y_hole[ev.view] = self.y_hole[ev.view] + np.array(ev.shift_px)
        self._streak[ev.view].clear()
        self.events.append(ev)

    def summary(self) -> str:
        return "; ".join(
            f"the {e.view} camera moved ({e.magnitude_px:.1f} px at the hole, t={e.time_s:.2f}s)"
            for e in self.events
        )


class PegStepDetector:
    """Camera motion while the hole is hidden (the peg hovering over it): a step in one
    view's peg measurement that the robot's own motion does not explain.

    Per tick, the peg point each view should show is predicted from the last measurement
    and the kinematic point's motion through the estimate (``y + proj(M, p) - proj(M,
    p_prev)``; the estimate's error cancels to first order). A residual above ``jump_px``
    in one view while the other view agrees with the prediction (below ``jump_px / 2``),
    followed by ``confirm_frames`` frames that agree with the *new* level (residuals below
    ``quiet_px`` or a fifth of the step, whichever is larger: the servo reacts to the step,
    which the prediction follows only roughly; a one-frame outlier would snap back by the
    whole step), is a camera motion by that step.
    For a small pan or shift the hole's image moves by about the same step (both points
    are a few cm apart at the same depth)."""

    def __init__(
        self, *, jump_px: float = 4.0, quiet_px: float = 1.5, confirm_frames: int = 3
    ) -> None:
        self.jump_px, self.quiet_px, self.confirm = float(jump_px), float(quiet_px), confirm_frames
        self._candidate: tuple[str, float, np.ndarray, int] | None = None  # view, t, step, n

    def reset(self) -> None:
        self._candidate = None

    def update(
        self,
        t: float,
        phase: str,
        residual: Mapping[str, np.ndarray],
        hole_seen: frozenset[str] | set[str] = frozenset(),
    ) -> list[CameraMotion]:
        """``residual``: ``{side: measured - predicted (2,)}`` [px] of this tick (both
        views, fresh measurements only); ``hole_seen``: views whose hole point was measured
        this tick (there :class:`HoleMonitor` decides). The camera motions confirmed now."""
        r = {s: float(np.hypot(*v)) for s, v in residual.items()}
        c = self._candidate
        if c is not None:
            view, t0, step, n = c
            quiet = max(self.quiet_px, 0.2 * float(np.hypot(*step)))
            if view in hole_seen or max(r.values(), default=0.0) > quiet:
                self._candidate = None  # not a clean step
            elif n + 1 >= self.confirm:
                self._candidate = None
                return [CameraMotion(view, float(t0), phase, (float(step[0]), float(step[1])))]
            else:
                self._candidate = (view, t0, step, n + 1)
            return []
        jumped = [s for s, v in r.items() if v > self.jump_px]
        if (
            len(jumped) == 1
            and jumped[0] not in hole_seen
            and all(v < self.jump_px / 2 for s, v in r.items() if s != jumped[0])
        ):
            s = jumped[0]
            self._candidate = (s, t, np.asarray(residual[s], float)[:2].copy(), 0)
        return []


class CameraWatch:
    """Both signs of camera motion, per tick: the hole re-measured somewhere else
    (:class:`HoleMonitor`), or, the hole hidden, a step in one view's peg point the robot's
    motion does not explain (:class:`PegStepDetector`, fed with fresh, non-dead-reckoned
    measurements only). ``y_hole``: the loop's hole points, moved in place on a motion."""

    def __init__(self, y_hole: dict[str, np.ndarray], *, moved_px: float = 2.0) -> None:
        self.holes = HoleMonitor(y_hole, moved_px=moved_px)
        self.steps = PegStepDetector()
        self._prev: tuple[dict[str, np.ndarray], np.ndarray] | None = None  # (y, p)

    @property
    def events(self) -> list[CameraMotion]:
        return self.holes.events

    def summary(self) -> str:
        return self.holes.summary()

    def update(
        self,
        t: float,
        phase: str,
        measurement: Any,
        p: np.ndarray,
        models: Callable[[], Mapping[str, np.ndarray]],
    ) -> list[CameraMotion]:
        """This tick's camera motions. ``measurement``: the loop's
        :class:`~qpservo.run.measurement.PegMeasurement`; ``p``: the kinematic point (3,)
        [m]; ``models()``: the projection matrices in use (called only when needed)."""
        m = measurement
        hole = m.hole_measured
        events = self.holes.update(t, phase, hole) if hole else []
        if events:
            self.steps.reset()
        prev, fresh = self._prev, all(m.fresh.values()) and not m.dead_reckoning
        self._prev = ({s: m.last[s].copy() for s in SIDES}, p.copy()) if fresh else None
        if fresh and prev is not None and not events:
            Ms = models()
            res = {
                s: m.last[s] - (prev[0][s] + project(Ms[s], p) - project(Ms[s], prev[1]))
                for s in SIDES
            }
            for ev in self.steps.update(t, phase, res, set(hole)):
                self.holes.adopt(ev)
                events.append(ev)
        return events


def adopt_camera_motion(ev: CameraMotion, servo: Any, measurement: Any) -> None:
    """A camera moved by ``ev.shift_px`` at the hole: its estimate is translated in the image
    and re-opened (``servo.estimators[view].shift_image``), and the measurement's static hole
    (and dead-reckoning anchor) moves with it (``measurement.camera_moved``)."""
    shift = np.array(ev.shift_px)
    servo.estimators[ev.view].shift_image(shift)
    measurement.camera_moved(ev.view, shift)
