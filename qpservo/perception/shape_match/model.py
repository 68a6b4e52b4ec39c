"""ShapeModel: edge points and directions of a template, per pyramid level.

Convention (the matcher's pose): a template point p_t lands in the image at
(x, y) + R(angle) diag(scale_x, scale_y) (p_t - ref), R acting on (x right, y down) pixel
coordinates, so a positive angle turns +x toward +y (clockwise on screen). ref is the
template mask's centroid. A circularly symmetric template has no angle; its matches are
ellipses R(axis angle) diag(scale_x, scale_y) (see Match).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from qpservo.perception.shape_match.contour import (
    EdgeContour,
    as_coverage,
    mask_contours,
    snap_to_image,
)
from qpservo.perception.shape_match.pyramid import (
    Level,
    ShapeMatchError,
    auto_contrast,
    gradients,
    score,
    to_grey,
)
from qpservo.perception.shape_match.region import orient
from qpservo.perception.shape_match.template_geometry import (
    on_circle,
    rotation_information,
    round_contours,
    symmetry_centre,
)

if TYPE_CHECKING:
    from qpservo.perception.shape_match.match import Match

TOP_RADIUS_PX = 8.0  # the top pyramid level keeps the template at least this large
SWEEP_RADIUS_PX = 24.0  # a weakly keyed template's angle is swept where it is this large
# a template whose angle-telling (key) points are fewer than this share of its edge points is
# weakly keyed too: its ring dominates eq. 2, so a plain coarse search ranks the angle by noise
# (measured on the rendered refuelling port: a hinge with 5.9 % of the points, 14/60 angles right
# without the sweep, 30/30 with it; the bracket's share is 58 %, the synthetic rings' 0.9 %)
WEAK_KEY_SHARE = 0.15
UNOBSERVABLE_PX = 2.0  # rotation information below this many px of tangential edge: none


@dataclass(frozen=True)
class LevelPoints:
    """The template on one level: points (N, 2) relative to ref and unit directions (N, 2)
    [level px], and the largest point radius [level px]."""

    points: np.ndarray
    normals: np.ndarray
    r_max: float
    key: np.ndarray  # (N,) bool: points whose normal is far from radial (tell the angle)
    round: np.ndarray  # (N,) bool: points on the template's circular part (see on_circle)
    contour: np.ndarray  # (N,) int: which contour each point is on (in order along it)


def _edge(c: EdgeContour) -> EdgeContour:
    if c.corner is None or c.corner.all():
        return c
    return EdgeContour(c.points[~c.corner], c.normals[~c.corner], c.hole)


def _check_range(name: str, r, lo: float, hi: float) -> tuple[float, float]:
    a, b = (float(v) for v in r)
    if not (lo <= a <= b <= hi):
        raise ShapeMatchError(f"shape model: {name}={r!r} must be (low, high) within [{lo}, {hi}]")
    return a, b


class ShapeModel:
    """A shape template for :meth:`find`. Build it with :meth:`from_mask` or
    :meth:`from_image`; it keeps a small cache of search kernels per image size."""

    def __init__(
        self,
        contours: list[EdgeContour],
        coverage: np.ndarray,
        *,
        angle_range_deg=(-180.0, 180.0),
        scale_range=(0.85, 1.15),
        anisotropic: bool = True,
        pyramid_levels: int | None = None,
    ):
        self.angle_range_deg = _check_range("angle_range_deg", angle_range_deg, -360, 360)
        self.scale_range = _check_range("scale_range", scale_range, 0.05, 20)
        self.anisotropic = bool(anisotropic)
        m = cv2.moments(coverage)
        self.ref = np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])  # (2,) template px
        self.contours = tuple(  # the region's boundaries (Match.contour, Match.region)
            (
                orient((c.points if c.boundary is None else c.boundary) - self.ref, hole=c.hole),
                c.hole,
            )
            for c in contours
        )
        # edge points (corners left out: their normals are unreliable) [template px]
        self.points = np.vstack([_edge(c).points for c in contours]) - self.ref  # (N, 2)
        self.normals = np.vstack([_edge(c).normals for c in contours])  # (N, 2)
        r_max = float(np.max(np.linalg.norm(self.points, axis=1)))
        self.r_max = r_max
        auto = 1 + int(np.floor(np.log2(max(r_max / TOP_RADIUS_PX, 1.0))))
        self.n_levels = min(auto, 6) if pyramid_levels is None else int(pyramid_levels)
        if not 1 <= self.n_levels <= 8:
            raise ShapeMatchError(f"shape model: pyramid_levels must be 1..8, got {pyramid_levels}")
        self.round_contours = round_contours(contours, self.ref)
        if self.round_contours:  # the circles' centre; else where the normals meet
            self.symmetry_centre = np.mean([c for _, c, _ in self.round_contours], axis=0)
        else:
            self.symmetry_centre = symmetry_centre(self.points, self.normals)  # (2,) rel. ref
        self.levels = [self._level(contours, lv) for lv in range(self.n_levels)]
        self.rotation_information_px = rotation_information(self.points, self.normals)
        self.rotation_observable = self.rotation_information_px >= UNOBSERVABLE_PX
        self.sweep_level = int(
            np.clip(np.floor(np.log2(max(r_max / SWEEP_RADIUS_PX, 1.0))), 0, self.n_levels - 1)
        )
        few_keys = float(self.levels[0].key.mean()) < WEAK_KEY_SHARE
        self.rotation_weak = self.rotation_observable and (few_keys or self._weak_at_top(coverage))
        self._cache: dict = {}

    def _level(self, contours: list[EdgeContour], lv: int) -> LevelPoints:
        k = 2**lv
        pts, nrm, rnd, ids = [], [], [], []
        circles = {i: (c, r) for i, c, r in self.round_contours}
        for i, c in enumerate(map(_edge, contours)):
            p_c, n_c = (c.points[::k] - self.ref) / k, c.normals[::k]
            pts.append(p_c)
            nrm.append(n_c)
            ids.append(np.full(len(p_c), i))
            if i in circles:
                rnd.append(on_circle(p_c, n_c, circles[i][0] / k, circles[i][1] / k))
            else:
                rnd.append(np.zeros(len(p_c), bool))
        p, n = np.vstack(pts), np.vstack(nrm)
        d = p - self.symmetry_centre / k
        sine = np.abs(n[:, 0] * d[:, 1] - n[:, 1] * d[:, 0]) / np.maximum(
            np.linalg.norm(d, axis=1), 1e-9
        )
        r_max = float(np.max(np.linalg.norm(p, axis=1)))
        return LevelPoints(p, n, r_max, sine > 0.5, np.concatenate(rnd), np.concatenate(ids))

    def _weak_at_top(self, coverage: np.ndarray) -> bool:
        """Does the template look the same at every angle on the top level (a ring with a
        small key)? Then the top levels search one angle and the angle is swept lower."""
        top = self.n_levels - 1
        if top <= self.sweep_level:
            return False
        img: np.ndarray = coverage.astype(np.float32) * 100.0
        for _ in range(top):
            img = cv2.pyrDown(img)
        gx, gy = gradients(img, sigma=0.7)
        lvl = Level(gx, gy, 0.5 * auto_contrast(gx, gy), float(2**top))
        lp = self.levels[top]
        c = self.ref / 2**top
        angles = np.radians(np.arange(0.0, 360.0, 5.0))
        cos, sin = np.cos(angles)[:, None], np.sin(angles)[:, None]
        px, py = lp.points[:, 0], lp.points[:, 1]
        pts = np.stack([c[0] + cos * px - sin * py, c[1] + sin * px + cos * py], axis=-1)
        nx, ny = lp.normals[:, 0], lp.normals[:, 1]
        dirs = np.stack([cos * nx - sin * ny, sin * nx + cos * ny], axis=-1)
        return bool(np.min(score(lvl, pts, dirs, "same")) > 0.8)

    # ---- construction -------------------------------------------------------------------

    @classmethod
    def from_mask(
        cls,
        mask: np.ndarray,
        *,
        angle_range_deg: tuple[float, float] = (-180.0, 180.0),
        scale_range: tuple[float, float] = (0.85, 1.15),
        anisotropic: bool = True,
        pyramid_levels: int | None = None,
        min_length_px: float = 12.0,
    ) -> ShapeModel:
        """A model from a mask (H, W) (bool, uint8 0/255, or float coverage in [0, 1]):
        edge points on its sub-pixel contour, directions pointing into the mask (an
        object brighter than its surroundings has polarity "same"), ref = its centroid.

        angle_range_deg [deg] and scale_range are the search ranges (find() may narrow
        them); anisotropic: scale_x and scale_y apart; pyramid_levels: None = automatic
        (the template >= 8 px in radius on the top level); contours shorter than
        min_length_px [px] are ignored.
        """
        cov = as_coverage(mask)
        return cls(
            mask_contours(cov, min_length_px=min_length_px), cov,
            angle_range_deg=angle_range_deg, scale_range=scale_range,
            anisotropic=anisotropic, pyramid_levels=pyramid_levels,
        )  # fmt: skip

    @classmethod
    def from_image(
        cls,
        image: np.ndarray,
        mask: np.ndarray,
        *,
        angle_range_deg: tuple[float, float] = (-180.0, 180.0),
        scale_range: tuple[float, float] = (0.85, 1.15),
        anisotropic: bool = True,
        pyramid_levels: int | None = None,
        min_length_px: float = 12.0,
        search_px: float = 3.0,
        min_contrast: float | None = None,
    ) -> ShapeModel:
        """A model cut from a real image (uint8 grey (H, W) or RGB (H, W, 3)) along its
        mask (H, W): the mask's contour snapped to the image's edges within +-search_px
        [px], with the image's gradient directions (so "same" polarity means the image's
        own); points where the image's edge is below min_contrast [grey/px] (default:
        automatic) are dropped. Other options as :meth:`from_mask`."""
        grey = to_grey(image)
        cov = as_coverage(mask)
        if grey.shape != cov.shape:
            raise ShapeMatchError(
                f"shape model: image {grey.shape} and mask {cov.shape} differ in size"
            )
        gx, gy = gradients(grey, sigma=1.0)
        contrast = auto_contrast(gx, gy) if min_contrast is None else float(min_contrast)
        contours = snap_to_image(
            mask_contours(cov, min_length_px=min_length_px), grey, search_px=search_px,
            min_contrast=contrast,
        )  # fmt: skip
        return cls(
            contours, cov, angle_range_deg=angle_range_deg, scale_range=scale_range,
            anisotropic=anisotropic, pyramid_levels=pyramid_levels,
        )  # fmt: skip

    # ---- use ------------------------------------------------------------------------------

    def find(
        self,
        image: np.ndarray,
        *,
        min_score: float = 0.7,
        max_matches: int = 1,
        roi: tuple[float, float, float, float] | None = None,
        polarity: str = "any",
        angle_range_deg: tuple[float, float] | None = None,
        scale_range: tuple | None = None,
        min_contrast: float | None = None,
        greediness: float = 0.5,
        levels: int | None = None,
        perspective: bool = True,
    ) -> list[Match]:
        """Matches of this model in a uint8 grey (H, W) or RGB (H, W, 3) image, best
        first (list[Match], at most max_matches, each scoring >= min_score by eq. 2).

        roi: (x, y, w, h) [px] where the reference point may lie (None: anywhere);
        polarity: "same" | "global" | "any"; angle_range_deg [deg] and scale_range
        ((low, high), or ((low_x, high_x), (low_y, high_y))) override the model's;
        min_contrast [grey/px] (None: automatic); greediness: coarse levels keep
        candidates scoring at least greediness * min_score; levels: how many pyramid
        levels to use (None: the model's); perspective: a template whose rotation is
        observable is refined by a homography at the end (a tilted view of a planar
        part), carried in ``Match.homography`` and by its contours (``Match.apply``).
        """
        from qpservo.perception.shape_match.search import find_matches

        return find_matches(
            self, image, min_score=min_score, max_matches=max_matches, roi=roi,
            polarity=polarity, angle_range_deg=angle_range_deg, scale_range=scale_range,
            min_contrast=min_contrast, greediness=greediness, levels=levels,
            perspective=perspective,
        )  # fmt: skip

    def track(
        self,
        image: np.ndarray,
        previous: Match,
        *,
        window_px: float = 24.0,
        angle_window_deg: float = 6.0,
        scale_window: float = 0.04,
        levels: int = 3,
        **options,
    ) -> list[Match]:
        """Tracking: find() within +-window_px [px] of a previous Match's reference point,
        +-angle_window_deg [deg] and +-scale_window around its angle and scales, on at most
        `levels` pyramid levels (the window is small). Other options as :meth:`find`.
        A weakly keyed template whose key is hidden (the match's angle_deg None, its
        key_score set) keeps the previous pose's angle until the key is seen again."""
        w = float(window_px)
        roi = (previous.x - w, previous.y - w, 2 * w + 1, 2 * w + 1)
        # a weakly keyed match whose key was hidden (angle_deg None, key_score set) still
        # carries its pose's angle: tracking keeps to it, so the angle stays continuous
        # while the key is covered instead of being guessed afresh over the whole circle
        hidden_key = previous.angle_deg is None and previous.key_score is not None
        a_prev = previous.axis_angle_deg if hidden_key else previous.angle_deg
        if a_prev is None or not self.rotation_observable:
            arange = self.angle_range_deg
        else:
            aw = float(angle_window_deg)
            arange = (a_prev - aw, a_prev + aw)
        sw = float(scale_window)
        if self.rotation_observable:  # each axis around its own previous scale
            srange: tuple = tuple(
                (max(s - sw, 0.05), s + sw) for s in (previous.scale_x, previous.scale_y)
            )
        else:  # an ellipse's axes need not be the searched x/y axes: one range for both
            lo = min(previous.scale_x, previous.scale_y) - sw
            srange = (max(lo, 0.05), max(previous.scale_x, previous.scale_y) + sw)
        opts: dict[str, Any] = {
            "roi": roi, "scale_range": srange, "levels": min(self.n_levels, int(levels)),
        }  # fmt: skip
        found = self._refined(image, previous, a_prev, w, arange, opts, options)
        if not found:  # moved too far for the refinement's basin: search the window
            found = self.find(image, angle_range_deg=arange, **opts, **options)
        if a_prev is not None and found and found[0].angle_deg is None and self.rotation_weak:
            # the key is hidden in this frame: the ring alone scores every angle of the
            # window alike, so hold the last pose's angle (a zero-width angle range)
            held = self.find(image, angle_range_deg=(a_prev, a_prev), **opts, **options)
            if held and held[0].angle_deg is None:
                return held
        return found

    def _refined(self, image, previous: Match, a_prev, window_px: float, arange, opts, options):
        """Tracking's first try: the previous pose refined down the pyramid (no search),
        kept if it scores min_score and stays within the window and the angle range; else
        [] (the caller searches the window). About half the window search's time."""
        from qpservo.perception.shape_match.search import find_matches

        angle = previous.axis_angle_deg if a_prev is None else a_prev
        start = np.array(
            [previous.x, previous.y, np.radians(angle), previous.scale_x, previous.scale_y]
        )
        found = find_matches(self, image, angle_range_deg=arange, start=start, **opts, **options)
        if not found:
            return []
        m = found[0]
        a_new = m.axis_angle_deg if m.angle_deg is None else m.angle_deg
        inside = max(abs(m.x - previous.x), abs(m.y - previous.y)) <= window_px
        turned = abs((a_new - angle + 180.0) % 360.0 - 180.0)
        return found if inside and turned <= 0.5 * (arange[1] - arange[0]) + 1e-6 else []
