"""Frame-rate tracking of the chosen peg and hole points in both views.

Two modes (``perception.tracking``):

* ``lk``: pyramidal Lucas-Kanade on the chosen point and its supporting candidates,
  with a forward-backward check (``lk_fb_max_px``) and a patch-residual bound
  (``lk_residual_max``). A point that fails is carried by the median motion of the
  supporting points that passed; with too few of those the track is *lost*, which is
  reported and followed by re-acquisition: the point is measured again from the
  masks by its semantic role (``peg_bottom_center``, ``hole_top_center``).
* ``reanchor``: every frame, the semantic point is measured again from the object's
  mask geometry (sub-pixel, no drift); LK supplies the prediction that gates the
  measurement (a jump larger than ``reanchor_max_jump_px`` is rejected) and carries
  the point through frames where the geometry is not measurable (e.g. the hole's rim
  hidden by the peg, or the peg's bottom inside the hole).

The hole is static in the images (fixed cameras, fixed fixture), so its point is
held when it cannot be measured or tracked.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np

from qpservo.perception.measure import measure_semantic, start_plane
from qpservo.perception.read_region import Box, lk_reach_px, read_box
from qpservo.perception.segmentation import (
    SegmentationError,
    contours_of,
    learned_masks,
    object_mask,
    segment_object,
)
from qpservo.perception.semantic import (
    HolePlane,
    SemanticError,
)
from relations.names import VIEWS

__all__ = [  # measure_semantic and start_plane live in qpservo.perception.measure
    "LKTracker",
    "StereoTracker",
    "TrackState",
    "measure_semantic",
    "start_plane",
    "to_gray",
]

Status = Literal["reanchored", "tracked", "carried", "held", "reacquired", "lost"]
OBJECTS = ("peg", "hole")
SEMANTIC = {"peg": "peg_bottom_center", "hole": "hole_top_center"}
ROI_MARGIN_PX = 40


@dataclass(frozen=True)
class TrackState:
    """One object's point in one view after a frame.

    uv: (2,) [px]. status: how it was obtained this frame. fb_error_px: forward-backward
    error of the point's own LK track (nan if not tracked). n_support: supporting points
    that passed the checks. message: why, for anything but a clean update.
    """

    view: str
    obj: str
    uv: np.ndarray
    status: Status
    fb_error_px: float = float("nan")
    n_support: int = 0
    message: str = ""


#: an object's LK step in one view: its prediction (2,) [px] (None: lost) and its state
_Step = tuple[np.ndarray | None, TrackState]


def to_gray(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)


class LKTracker:
    """Pyramidal LK with forward-backward check and residual bound on a point set."""

    def __init__(self, settings: Any):
        self.win = (settings.lk_win_px, settings.lk_win_px)
        self.levels = settings.lk_levels
        self.fb_max = settings.lk_fb_max_px
        self.res_max = settings.lk_residual_max
        self.crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)

    def track(
        self, prev: Any, cur: Any, pts: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """pts (N, 2) in ``prev`` -> (new (N, 2), ok (N,) bool, fb error (N,) [px]).

        prev, cur: (H, W) uint8 frames."""
        if len(pts) == 0:
            return np.zeros((0, 2)), np.zeros(0, bool), np.zeros(0)
        p0 = pts.astype(np.float32).reshape(-1, 1, 2)
        kw = dict(winSize=self.win, maxLevel=self.levels, criteria=self.crit)
        p1, st1, err1 = cv2.calcOpticalFlowPyrLK(prev, cur, p0, None, **kw)  # type: ignore[call-overload]
        p0b, st2, _ = cv2.calcOpticalFlowPyrLK(cur, prev, p1, None, **kw)  # type: ignore[call-overload]
        fb = np.linalg.norm((p0b - p0).reshape(-1, 2), axis=1)
        h, w = cur.shape[:2]
        new = p1.reshape(-1, 2).astype(np.float64)
        inside = (new[:, 0] >= 0) & (new[:, 0] < w) & (new[:, 1] >= 0) & (new[:, 1] < h)
        ok = (
            (st1.ravel() == 1)
            & (st2.ravel() == 1)
            & (fb < self.fb_max)
            & (err1.ravel() < self.res_max)
            & inside
        )
        return new, ok, fb


class StereoTracker:
    """Tracks a Selection's chosen points through a stream of stereo pairs.

    ``StereoTracker(task, selection, images)`` starts at the selection's points on the
    images the selection was made on; ``update(images)`` -> {view: {obj: TrackState}};
    ``points()`` -> {view: (4,) [u_peg, v_peg, u_hole, v_hole]}. ``mode`` defaults to
    ``task.perception.tracking``; ``planes`` ({view: HolePlane}) default to the hole
    opening's plane in the first images (``semantic.hole_plane``). ``hole_gate(view,
    held_uv, lk_prediction_or_None) -> bool``, when set: whether this frame re-measures the
    static hole in re-anchor mode (False: held at ``held_uv``, its LK step still run).
    """

    hole_gate: Callable[[str, np.ndarray, np.ndarray | None], bool] | None = None

    def __init__(
        self,
        task: Any,
        selection: Any,
        images: dict,
        *,
        mode: str | None = None,
        planes: dict[str, HolePlane | None] | None = None,
    ):
        self.task = task
        self.settings = task.perception
        self.mode = mode or self.settings.tracking
        if self.mode not in ("lk", "reanchor"):
            raise ValueError(f"tracking mode must be 'lk' or 'reanchor', got {self.mode!r}")
        self.lk = LKTracker(self.settings)
        self.prev: dict[str, Any] = {v: to_gray(images[v]) for v in VIEWS}
        self.uv = {v: {o: selection.point(o, v) for o in OBJECTS} for v in VIEWS}
        self.support = {
            v: {
                o: np.array(getattr(selection, o)[v].chosen.support, float).reshape(-1, 2)
                for o in OBJECTS
            }
            for v in VIEWS
        }
        self.image_size = (images[VIEWS[0]].shape[1], images[VIEWS[0]].shape[0])
        self.rims: dict[str, np.ndarray | None] = {}
        outers: dict[str, np.ndarray | None] = {}
        masks: dict[str, np.ndarray | None] = {}
        # the learned segmenter's masks of the current frame per view (None: HSV)
        self._raw = {v: learned_masks(images[v], self.settings) for v in VIEWS}
        for v in VIEWS:  # the opening's rim, while no peg is over it (static afterwards)
            try:
                raw = (self._raw[v] or {}).get("hole")
                m = segment_object(images[v], "hole", self.settings, raw=raw)
                self.rims[v] = m.inner[0] if m.inner else None
                outers[v], masks[v] = m.outer, m.mask
            except SegmentationError:
                self.rims[v] = outers[v] = masks[v] = None
        if planes is None:  # the opening's plane (see semantic.hole_plane)
            planes = {
                v: start_plane(
                    task, images[v], self.rims[v], outers[v], raw=self._raw[v], mask=masks[v]
                )
                for v in VIEWS
            }
        self.planes = planes
        self._memo: dict[str, dict[str, dict]] = {v: {o: {} for o in OBJECTS} for v in VIEWS}
        self.frames = 0
        self.losses = 0
        self.last_motion_px = 0.0  # the farthest a tracked point moved in the last frame
        self.last: dict[str, dict[str, TrackState]] = {}
        self._roi_half = {
            v: {o: self._roi_size(images[v], o, self.uv[v][o], v) for o in OBJECTS} for v in VIEWS
        }

    def _roi_size(self, image: np.ndarray, obj: str, uv: np.ndarray, view: str) -> int:
        try:
            mask = object_mask(image, obj, self.settings, raw=(self._raw[view] or {}).get(obj))
        except SegmentationError:
            return max(image.shape[:2])
        c, _ = contours_of(mask)
        ext = np.abs(c - uv).max() if len(c) else max(image.shape[:2])
        return int(ext + ROI_MARGIN_PX)

    def read_regions(self, *, motion_px: float) -> dict[str, Box | None] | None:
        """Per view, the box of the next frame this tracker reads (LK around its points,
        the measurement windows; ``qpservo.perception.read_region``), None for a view it
        reads most of; None for both when it reads whole frames (the learned segmenter
        takes the whole image). ``motion_px``: how far a point may move in a frame."""
        if any(self._raw[v] is not None for v in VIEWS) or self.last_motion_px > motion_px / 2:
            return None  # the whole image is read, or the points move fast: whole frames
        reach = lk_reach_px(self.settings.lk_win_px, self.settings.lk_levels)
        out: dict[str, Box | None] = {}
        for v in VIEWS:
            windows = [(self.uv[v][o], self._roi_half[v][o]) for o in OBJECTS]
            lk = np.vstack(self._lk_points(v))
            out[v] = read_box(windows, lk, self.image_size, lk_reach=reach, motion_px=motion_px)
        return out

    def _lk_points(self, v: str) -> list[np.ndarray]:
        """Per object, the points LK tracks in view ``v``: (1 + S, 2), the point then its
        S supporting points [px]."""
        return [np.vstack([self.uv[v][o][None], self.support[v][o]]) for o in OBJECTS]

    def points(self) -> dict[str, np.ndarray]:
        return {v: np.concatenate([self.uv[v]["peg"], self.uv[v]["hole"]]) for v in VIEWS}

    def update(self, images: dict) -> dict[str, dict[str, TrackState]]:
        out: dict[str, dict[str, TrackState]] = {}
        before = self.points()
        for v in VIEWS:
            gray = to_gray(images[v])
            self._raw[v] = learned_masks(images[v], self.settings)
            steps = self._lk_steps(v, gray)
            out[v] = {o: self._update_one(v, o, images[v], steps[o]) for o in OBJECTS}
            self.prev[v] = gray
        self.frames += 1
        self.last = out
        now = self.points()
        self.last_motion_px = max(float(np.abs(now[v] - before[v]).max()) for v in VIEWS)
        return out

    def _lk_steps(self, v: str, gray: np.ndarray) -> dict[str, _Step]:
        """Every object's LK prediction in view ``v`` (``_lk_step``), from one LK pass each
        way over all their points: LK tracks each point on its own, so a point's result
        does not depend on the others tracked with it, and the two image pyramids are
        built once a frame instead of once an object."""
        sets = self._lk_points(v)
        new, ok, fb = self.lk.track(self.prev[v], gray, np.vstack(sets))
        out, i = {}, 0
        for o, pts in zip(OBJECTS, sets, strict=True):
            j = i + len(pts)
            out[o] = self._lk_step(v, o, pts, (new[i:j], ok[i:j], fb[i:j]))
            i = j
        return out

    def _lk_step(
        self, v: str, o: str, pts: np.ndarray, tracked: tuple[np.ndarray, np.ndarray, np.ndarray]
    ) -> _Step:
        """LK prediction of the point from its LK result ``tracked`` (``LKTracker.track``
        of ``pts``, the point then its supporting points); None when lost."""
        new, ok, fb = tracked
        n_sup = int(ok[1:].sum())
        # keep the supporting points that passed (drop the others)
        self.support[v][o] = new[1:][ok[1:]]
        if ok[0]:
            return new[0], TrackState(v, o, new[0], "tracked", float(fb[0]), n_sup)
        if n_sup >= 2:
            d = np.median(new[1:][ok[1:]] - pts[1:][ok[1:]], axis=0)
            p = self.uv[v][o] + d
            return p, TrackState(
                v,
                o,
                p,
                "carried",
                float(fb[0]),
                n_sup,
                "point failed the LK checks; "
                f"carried by the median motion of {n_sup} supporting points",
            )
        return None, TrackState(
            v,
            o,
            self.uv[v][o],
            "lost",
            float(fb[0]),
            n_sup,
            f"LK lost the {o} point (fb error {fb[0]:.2f} px, {n_sup} supporting points)",
        )

    def _measure(self, v: str, o: str, image: np.ndarray, near: np.ndarray) -> np.ndarray:
        memo = self._memo[v][o]
        uv = measure_semantic(
            image,
            o,
            self.task,
            near=near,
            roi_half_px=self._roi_half[v][o],
            plane=self.planes.get(v),
            rim=self.rims.get(v),
            memo=memo,
            raw=self._raw.get(v),
        )
        memo["frame"] = self.frames  # the bottom-face fit in memo["face"] is this frame's
        return uv

    def peg_face(self, view: str) -> np.ndarray | None:
        """The peg's bottom-face fit (4,) of the last frame in ``view`` (in its plane's
        frame, ``peg_projective.fit_polygon_projective``), or None when that frame did not
        measure it (see ``qpservo.perception.yaw``)."""
        memo = self._memo[view]["peg"]
        if memo.get("frame") != self.frames - 1:
            return None
        return memo.get("face")

    def _update_one(self, v: str, o: str, image: np.ndarray, step: _Step) -> TrackState:
        """One object's update in one view from its LK step (``_lk_steps``)."""
        pred, state = step
        if self.mode == "reanchor":
            gate = self.hole_gate
            if o == "hole" and gate is not None and not gate(v, self.uv[v][o].copy(), pred):
                held, fb, n = self.uv[v][o].copy(), state.fb_error_px, state.n_support
                msg = "static hole: not re-measured this frame (hole_gate), held"
                return TrackState(v, o, held, "held", fb, n, msg)
            return self._reanchor(v, o, image, pred, state)
        return self._plain_lk(v, o, image, pred, state)

    def _reanchor(self, v, o, image, pred: np.ndarray | None, state: TrackState) -> TrackState:
        """The semantic point measured near the LK prediction; LK (peg), lost, or held (the
        static hole) when it cannot be measured or jumps too far."""
        near = pred if pred is not None else self.uv[v][o]
        try:
            m = self._measure(v, o, image, near)
        except (SegmentationError, SemanticError) as exc:
            m, why = None, str(exc)
        if m is not None:
            jump = float(np.hypot(*(m - near)))
            if pred is None or jump <= self.settings.reanchor_max_jump_px:
                g = self.settings.reanchor_gain
                if pred is not None and g < 1.0 and state.status in ("tracked", "carried"):
                    m = pred + g * (m - pred)  # blend with the LK-propagated estimate
                self.uv[v][o] = m
                return TrackState(v, o, m, "reanchored", state.fb_error_px, state.n_support)
            why = f"re-anchored point jumped {jump:.1f} px from the LK prediction"
        fb, n = state.fb_error_px, state.n_support
        if pred is not None and o == "peg":
            self.uv[v][o] = pred
            msg = f"semantic point not measurable ({why}); using LK"
            return TrackState(v, o, pred, state.status, fb, n, msg)
        if o == "peg":
            self.losses += 1
            msg = f"{state.message}; semantic point not measurable ({why})"
            return TrackState(v, o, self.uv[v][o].copy(), "lost", fb, 0, msg)
        # the hole is static: hold it
        msg = f"semantic point not measurable ({why}); held"
        return TrackState(v, o, self.uv[v][o].copy(), "held", fb, n, msg)

    def _plain_lk(self, v, o, image, pred: np.ndarray | None, state: TrackState) -> TrackState:
        """LK's point; the hole held, a lost peg re-acquired by its semantic role."""
        fb = state.fb_error_px
        if pred is not None:
            self.uv[v][o] = pred
            return state
        if o == "hole":
            msg = state.message + "; hole held (static)"
            return TrackState(v, o, self.uv[v][o].copy(), "held", fb, state.n_support, msg)
        self.losses += 1
        try:
            m = self._measure(v, o, image, self.uv[v][o])
        except (SegmentationError, SemanticError) as exc:
            msg = state.message + f"; re-acquisition failed: {exc}"
            return TrackState(v, o, self.uv[v][o].copy(), "lost", fb, 0, msg)
        self.uv[v][o] = m
        msg = state.message + f"; re-acquired by its semantic role {SEMANTIC[o]}"
        return TrackState(v, o, m, "reacquired", fb, 0, msg)
