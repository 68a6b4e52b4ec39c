"""The eye-in-hand perception chain, per frame: segmentation -> (shape template match)
-> region O -> the servo's measurement (moments, extreme points, plane from depth).

``features="mask"``: region O is the segmenter's mask itself (its soft coverage when the
segmenter gives one), as in ``qpservo.run.eye_in_hand`` before the chain existed.

``features="matched"`` (the second paper's chain): a :class:`ShapeModel` is built from
the taught view's mask; each frame it is matched to the segmenter's mask (the pixels
the segmenter calls port; for the classical threshold, every pixel passing the
threshold, since an occluded ring is no longer one ring-shaped component): a cold
search over the whole image at the start, a tracking window around the last accepted
match after, and a cold search again when the tracked score falls below
``reacquire_score`` (the better-scoring of the two is kept: re-acquired when it is the
cold search's). Region O is the matched contours' region, its moments exact
(Green's theorem). With ``match.on: image`` the template is cut from the taught image
(its edges, ``ShapeModel.from_image``) and matched to the camera image, the cold search
within the mask's box (the whole image when nothing is segmented). The goal is taught
through the same path (the template matched to the taught view), so the goal and the
frames share the matcher's bias.

``features="mask"`` frames pass a jump gate (``region_jump``): a region whose area or
centroid moved farther from the last accepted frame's than the arm can move it in a few
frames (``MASK_AREA_JUMP``, ``MASK_SHIFT_JUMP``) is something else taken for the port
(an occluder the segmenter labels port, a distractor) and is ``rejected``.

A frame whose port is not segmented, or whose best match scores below ``min_score``, has
no observation: it is counted (``status`` ``lost`` / ``rejected``) and never learned
from (the tracking window stays at the last accepted match).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from qpservo.control.eye_in_hand import RegionObservation, extreme_points
from qpservo.features import Moments
from qpservo.perception.port_angle import AngleRead, GreyAngle, aligned
from qpservo.perception.port_segmentation import (
    ClassicalPortSegmenter,
    SegmentationFailed,
    Segmenter,
)
from qpservo.perception.port_soft import SoftAngle, port_masks, turned
from qpservo.perception.region_observation import fit_plane, normalised, observe_region
from qpservo.perception.shape_match import Match, ShapeMatchError, ShapeModel

#: a periodic cold search replaces a good track only when it scores this much better
VERIFY_MARGIN = 0.005

STATUSES = ("mask", "cold", "tracked", "reacquired", "rejected", "lost")

#: the mask features' jump gate (``region_jump``): the largest relative change of the
#: region's area from the last accepted frame, and the largest shift of its centroid over
#: the square root of its area (the region's size). At the task's 0.10 m/s, 15 cm from the
#: port and 30 frames/s, the arm changes the ring's area by ~4 % and shifts it by ~0.12 of
#: its size in one frame; the robot holds still on a rejected frame.
MASK_AREA_JUMP = 0.2
MASK_SHIFT_JUMP = 0.25


def region_jump(obs: RegionObservation, last: RegionObservation | None) -> str | None:
    """Why the mask region ``obs`` cannot be the port of the last accepted frame ``last``
    (its area or centroid jumped, ``MASK_AREA_JUMP`` / ``MASK_SHIFT_JUMP``), else None."""
    if last is None:
        return None
    a, a0 = obs.moments.m00, last.moments.m00
    change = abs(a - a0) / a0
    if change > MASK_AREA_JUMP:
        return (
            f"the region's area changed {100 * change:.0f}% from the last accepted frame "
            f"(more than {100 * MASK_AREA_JUMP:.0f}%): something else taken for the port"
        )
    m, m0 = obs.moments, last.moments
    shift = float(np.hypot(m.xg - m0.xg, m.yg - m0.yg))
    size = float(np.sqrt(a0))
    if shift > MASK_SHIFT_JUMP * size:
        return (
            f"the region's centroid moved {shift / size:.2f} of its size from the last "
            f"accepted frame (more than {MASK_SHIFT_JUMP:g}): something else taken for the port"
        )
    return None


@dataclass(frozen=True)
class ChainFrame:
    """One frame through the chain. ``status``: mask (features from the mask), cold
    (first match), tracked, reacquired (cold search after a weak track), rejected (no
    match scoring ``min_score``), lost (nothing segmented). ``mask`` (H, W) bool: what
    the segmenter called port (None when lost); ``contours``: the matched contours
    ((K_i, 2) [px], outer first); ``score``: the match's (eq. 2); ``observation``: the
    servo's measurement (None when rejected or lost); ``reason``: why, in words;
    ``angle``: the grey image's read of the angle (``perception.angle: grey``), None
    when not read (mask features, no such stage, no match)."""

    status: str
    mask: np.ndarray | None
    observation: RegionObservation | None
    contours: tuple[np.ndarray, ...] = ()
    score: float | None = None
    reason: str = ""
    region: np.ndarray | None = field(default=None, repr=False)  # (H, W) bool region O
    angle: AngleRead | None = None


def make_segmenter(task: Any) -> Segmenter:
    """The task's ``perception.segmenter``: the classical threshold (``segmentation``'s
    thresholds) or the U-Net (``unet_model``, else the shipped port model;
    ``ModelFileError`` says when there is none)."""
    p = task.perception
    if p.segmenter == "threshold":
        return ClassicalPortSegmenter.from_settings(task.segmentation)
    from qpservo.perception.unet import UNetSegmenter

    if p.unet_model:
        return UNetSegmenter(p.unet_model)
    return UNetSegmenter.for_task(task)


def region_raster(outer, holes, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: pixels whose centre lies in the region (outer minus holes) [px]."""
    img = np.zeros(shape, np.uint8)
    cv2.fillPoly(img, [np.round(c * 16).astype(np.int32) for c in outer], 1, cv2.LINE_8, 4)
    if holes:
        cv2.fillPoly(img, [np.round(c * 16).astype(np.int32) for c in holes], 0, cv2.LINE_8, 4)
    return img.astype(bool)


def match_observation(m: Match, depth: np.ndarray | None, K: np.ndarray, shape):
    """(RegionObservation, region raster) of a match: exact moments of the matched
    region in normalised coordinates, its extreme points, the plane fitted to the depth
    over it."""
    outer, holes = m.region.outer, m.region.holes
    polys = [normalised(c, K) for c in (*outer, *holes)]
    raster = region_raster(outer, holes, shape)
    plane = None if depth is None else fit_plane(raster, depth, K)
    pts = normalised(extreme_points(np.vstack(outer)), K)
    return RegionObservation(Moments.from_polygon(polys), pts, plane), raster


class PortChain:
    """Segmentation -> (template match) -> region O, per frame (module docstring)."""

    def __init__(
        self,
        segmenter: Segmenter,
        *,
        features: str = "mask",
        match: Any = None,
        soft: bool = False,
        exposure: str = "fixed",
        angle: str = "match",
    ):
        if features not in ("mask", "matched"):
            raise ValueError(f"perception.features must be 'mask' or 'matched', got {features!r}")
        self.segmenter, self.features = segmenter, features
        # the network's probability as the soft mask (matched features of a U-Net only)
        self.soft = bool(soft) and features == "matched" and hasattr(segmenter, "logits")
        if match is None:
            from qpservo.task.eye_in_hand import MatchSettings

            match = MatchSettings()
        self.match = match
        if exposure not in ("fixed", "taught"):
            raise ValueError(f"perception.exposure must be 'fixed' or 'taught', got {exposure!r}")
        self.exposure = exposure
        if angle not in ("match", "grey"):
            raise ValueError(f"perception.angle must be 'match' or 'grey', got {angle!r}")
        self.angle = angle if features == "matched" else "match"
        self._grey: GreyAngle | None = None
        self._bright: float | None = None  # the taught view's 99th-percentile brightness
        self._since_verify = 0
        self._soft_angle: SoftAngle | None = None
        self.model: ShapeModel | None = None
        self._last: Match | None = None
        self._last_region: RegionObservation | None = None  # mask features' last accepted

    @property
    def reads_angle(self) -> bool:
        """Whether frames carry the grey image's angle read (taught, ``angle: grey``)."""
        return self._grey is not None

    @classmethod
    def from_task(cls, task: Any) -> PortChain:
        p = task.perception
        return cls(
            make_segmenter(task),
            features=p.features,
            match=p.match,
            soft=p.soft,
            exposure=p.exposure,
            angle=p.angle,
        )

    # ---------------------------------------------------------------- segmentation
    def _segment(self, rgb: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None, str]:
        """(hard mask, soft weights or None, reason): the segmenter's port pixels."""
        if self.soft:  # the hard mask and the probability, from one forward pass
            mask, prob = port_masks(self.segmenter, rgb)
            if not mask.any():
                return None, None, "the segmenter found no port pixels"
            return mask, prob, ""
        try:
            masks = self.segmenter.segment(rgb)
        except SegmentationFailed as exc:
            if self.features == "matched" and isinstance(self.segmenter, ClassicalPortSegmenter):
                steel = self.segmenter.steel(rgb)  # the threshold's pixels, however broken
                return (steel, None, str(exc)) if steel.any() else (None, None, str(exc))
            return None, None, str(exc)
        mask = np.asarray(masks["port_top"], bool)
        if not mask.any():
            return None, None, "the segmenter found no port pixels"
        soft = masks.get("port_top_soft")
        return mask, (None if soft is None else np.asarray(soft, float)), ""

    # ---------------------------------------------------------------- teaching
    def teach(self, rgb: np.ndarray, depth: np.ndarray | None, K: np.ndarray) -> ChainFrame:
        """The taught view through the chain (matched: builds the template first);
        raises ``SegmentationFailed`` when the taught view has no port."""
        self._bright = float(np.percentile(rgb, 99))
        mask, soft, why = self._segment(rgb)
        if mask is None:
            raise SegmentationFailed(f"the taught view: {why}")
        self._soft_angle = None
        self._grey = None
        if self.features == "matched":
            cov = soft if soft is not None and not self.soft else mask
            sr = tuple(self.match.scale_range)
            self.model = (
                ShapeModel.from_image(rgb, cov, scale_range=sr)
                if self.match.on == "image"
                else ShapeModel.from_mask(cov, scale_range=sr)
            )
        self._last = None
        frame = self.observe(rgb, depth, K)
        if frame.observation is None:
            raise SegmentationFailed(f"the taught view: {frame.reason}")
        if self.soft and self._last is not None and soft is not None:
            m = self.match
            opts = {"min_score": m.min_score, "polarity": m.polarity}
            self._soft_angle = SoftAngle(soft, self._last, scale_range=m.scale_range, options=opts)
        if self.angle == "grey" and self._last is not None and frame.region is not None:
            self._grey = GreyAngle(rgb, self._last, frame.region)
        self._last = None  # the episode's first frame is a cold search
        self._last_region = None  # ... and passes the mask's jump gate
        return frame

    # ---------------------------------------------------------------- each frame
    def observe(self, rgb: np.ndarray, depth: np.ndarray | None, K: np.ndarray) -> ChainFrame:
        """One frame (see :class:`ChainFrame`)."""
        K = np.asarray(K, float)
        rgb = self._expose(rgb)
        mask, soft, why = self._segment(rgb)
        if self.features == "matched" and self.match.on == "image":
            return self._matched(mask, rgb, depth, K, rgb=rgb)
        if mask is None:
            return ChainFrame("lost", None, None, reason=why)
        if self.features == "mask":
            try:
                obs = observe_region(soft if soft is not None else mask, depth, K)
            except ValueError as exc:
                return ChainFrame("lost", mask, None, reason=str(exc))
            jump = region_jump(obs, self._last_region)
            if jump is not None:
                return ChainFrame("rejected", mask, None, reason=jump)
            self._last_region = obs
            return ChainFrame("mask", mask, obs, region=mask)
        cov = mask if self.soft or soft is None else soft
        img = np.round(255.0 * cov).astype(np.uint8)
        return self._matched(mask, img, depth, K, prob=soft if self.soft else None, rgb=rgb)

    def _expose(self, rgb: np.ndarray) -> np.ndarray:
        """``exposure: taught``: an under-exposed frame scaled so its 99th-percentile
        brightness is the taught view's (gain clipped to [1, 8], applied past 1.05)."""
        if self.exposure != "taught" or self._bright is None:
            return rgb
        gain = min(8.0, self._bright / max(float(np.percentile(rgb, 99)), 1.0))
        if gain <= 1.05:
            return rgb
        return np.clip(rgb.astype(np.float32) * gain, 0, 255).astype(np.uint8)

    def _roi(self, mask: np.ndarray | None):
        """Matching the image: the cold search's ROI from the mask's box (None: all)."""
        if self.match.on != "image" or mask is None or self.model is None:
            return None
        rows, cols = np.nonzero(mask)
        pad = self.model.r_max * self.match.scale_range[1]
        x0, y0 = cols.min() - pad, rows.min() - pad
        return (float(x0), float(y0), float(cols.max() + pad - x0), float(rows.max() + pad - y0))

    def _matched(self, mask, img, depth, K, *, prob=None, rgb=None) -> ChainFrame:
        assert self.model is not None, "teach() first: the template comes from the taught view"
        s = self.match
        opts = {"min_score": s.min_score, "polarity": s.polarity}
        best, status = None, "cold"
        try:
            if self._last is not None:
                found = self.model.track(img, self._last, window_px=s.window_px, **opts)
                best, status = (found[0], "tracked") if found else (None, "reacquired")
            self._since_verify += 1
            verify = s.verify_every > 0 and self._since_verify >= s.verify_every
            weak = best is None or best.score < s.reacquire_score
            if weak or verify:  # weak or no track, or a periodic check: search
                self._since_verify = 0
                found = self.model.find(img, roi=self._roi(mask), **opts)
                margin = 0.0 if weak else VERIFY_MARGIN  # a good track is left for a clearly better
                if found and (best is None or found[0].score > best.score + margin):
                    best, status = found[0], "cold" if self._last is None else "reacquired"
        except (np.linalg.LinAlgError, ShapeMatchError) as exc:  # a degenerate refinement
            return ChainFrame("rejected", mask, None, reason=f"the matcher failed: {exc}")
        if best is None:
            return ChainFrame(
                "rejected", mask, None, reason=f"no match scoring >= {s.min_score:.2f}"
            )
        seen = best
        if prob is not None and self._soft_angle is not None:  # the angle from the probability
            try:
                seen, _ = self._soft_angle.correct(best, prob)
            except (np.linalg.LinAlgError, ShapeMatchError):
                seen = best
        seen, read = self._grey_angle(seen, best, rgb)
        try:
            obs, raster = match_observation(seen, depth, K, img.shape[:2])
        except ValueError as exc:
            return ChainFrame("rejected", mask, None, score=best.score, reason=str(exc))
        self._last = best  # the hard match: the next frame's track starts there ...
        if read is not None and read.ok and self._grey is not None:  # ... at the grey angle
            self._last = turned(best, self._grey.a0_deg + read.theta_deg - best.axis_angle_deg)
        return ChainFrame(status, mask, obs, seen.contour, best.score, region=raster, angle=read)

    def _grey_angle(self, seen: Match, best: Match, rgb) -> tuple[Match, AngleRead | None]:
        """``perception.angle: grey``: the grey image's angle against the taught view,
        started at ``seen`` (the match, its angle from the probability when soft); when
        resolved, the taught region at that angle on ``best``'s centroid and area (else
        ``seen`` as it is, with the read)."""
        if self._grey is None or rgb is None:
            return seen, None
        read = self._grey.read(rgb, seen)
        if not read.ok:
            return seen, read
        return aligned(self._grey.taught, best, read.theta_deg), read
