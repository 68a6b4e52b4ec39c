"""Colour segmentation of the peg (green) and the hole fixture (red).

HSV thresholding with the task file's ranges (several bands per object, e.g. the
two red bands around the hue wrap-around), a morphological opening and closing,
then the largest connected component per object. Holes *inside* the component
are kept: the red fixture's inner contour is the hole's top rim.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from qpservo.settings import PerceptionSettings

OBJECTS = ("peg", "hole")


class SegmentationError(ValueError):
    """An object was not found in an image (what, which view, what to check)."""


@dataclass(frozen=True)
class ObjectMask:
    """One object's segmentation in one view.

    mask: (H, W) bool, the largest component with its interior holes kept.
    outer: (N, 2) float64 outer contour (u, v) [px].
    inner: list of (M, 2) float64 inner contours (holes of the component), largest first.
    area_px: pixel count of ``mask``.
    """

    name: str
    mask: np.ndarray
    outer: np.ndarray
    inner: list[np.ndarray] = field(default_factory=list)
    area_px: int = 0

    @property
    def centroid(self) -> np.ndarray:
        """Centroid (u, v) of the mask pixels, shape (2,) [px]."""
        vs, us = np.nonzero(self.mask)
        return np.array([us.mean(), vs.mean()])


def _check_image(image: np.ndarray, where: str) -> None:
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3:
        shape = getattr(image, "shape", type(image).__name__)
        raise ValueError(f"{where}: expected an (H, W, 3) uint8 RGB image, got {shape}")
    if image.dtype != np.uint8:
        raise ValueError(f"{where}: expected dtype uint8, got {image.dtype}")


def hsv_mask(image: np.ndarray, ranges: list) -> np.ndarray:
    """Raw threshold: union of the HSV bands. image (H, W, 3) uint8 RGB -> (H, W) uint8 {0, 255}."""
    _check_image(image, "hsv_mask")
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)
    out = np.zeros(image.shape[:2], np.uint8)
    for lo, hi in ranges:
        out |= cv2.inRange(hsv, np.array(lo, np.uint8), np.array(hi, np.uint8))
    return out


def clean_mask(raw: np.ndarray, *, kernel_px: int = 3) -> np.ndarray:
    """Opening (removes speckle) then closing (fills pinholes) with a square kernel."""
    if kernel_px <= 1:
        return raw
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (kernel_px, kernel_px))
    out = cv2.morphologyEx(raw, cv2.MORPH_OPEN, k)
    return cv2.morphologyEx(out, cv2.MORPH_CLOSE, k)


def largest_component(binary: np.ndarray) -> tuple[np.ndarray, int]:
    """The largest 8-connected component of a {0,255} image -> ((H, W) bool, area)."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    if n <= 1:
        return np.zeros(binary.shape, bool), 0
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return labels == best, int(stats[best, cv2.CC_STAT_AREA])


def contours_of(mask: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Outer contour and inner contours (holes) of a single-component bool mask."""
    m = mask.astype(np.uint8)
    cs, hier = cv2.findContours(m, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    if not cs:
        return np.zeros((0, 2)), []
    hier = hier[0]
    outers = [i for i in range(len(cs)) if hier[i][3] < 0]
    oi = max(outers, key=lambda i: cv2.contourArea(cs[i]))
    inner = [cs[i] for i in range(len(cs)) if hier[i][3] == oi]
    inner.sort(key=lambda c: -cv2.contourArea(c))
    return (
        cs[oi].reshape(-1, 2).astype(np.float64),
        [c.reshape(-1, 2).astype(np.float64) for c in inner],
    )


def outward_normals(contour: np.ndarray, *, inward: float = 1.0, k: int = 3) -> np.ndarray:
    """Unit normals (N, 2) of a closed contour (N, 2) pointing out of the region
    (``inward`` +1 for an outer contour, -1 for a hole's contour), from the chord over
    2 k neighbours."""
    c = contour.astype(np.float64)
    tang = np.roll(c, -k, axis=0) - np.roll(c, k, axis=0)
    tang /= np.maximum(np.linalg.norm(tang, axis=1, keepdims=True), 1e-9)
    normal = np.column_stack([tang[:, 1], -tang[:, 0]])  # one side; fix the sign below
    area2 = np.sum(c[:, 0] * np.roll(c[:, 1], -1) - np.roll(c[:, 0], -1) * c[:, 1])
    if area2 < 0:
        normal = -normal
    return normal * inward


def boundary_contours(mask: np.ndarray, *, supersample: int = 1) -> tuple[np.ndarray, list]:
    """``contours_of`` a bool mask, moved from the boundary pixels' centres onto the
    mask's edge (half a pixel outwards) and, for a mask rendered ``supersample`` times
    finer, scaled to image pixels (fine pixel i sits at (i + 0.5) / k - 0.5). The
    sub-pixel outline of an exact segmentation render, to measure perception against."""
    outer, inner = contours_of(mask)
    k = float(supersample)

    def place(c: np.ndarray, inward: float) -> np.ndarray:
        if len(c) >= 8:
            c = c + 0.5 * outward_normals(c, inward=inward)
        return (c + 0.5) / k - 0.5

    return place(outer, 1.0), [place(c, -1.0) for c in inner]


def colour_score(image: np.ndarray, name: str) -> np.ndarray:
    """A channel that is linear in a pixel's coverage by the object (anti-aliased edges
    mix colours linearly): G - (R+B)/2 for the green peg, R - (G+B)/2 for the red
    fixture. (H, W) float32."""
    im = image.astype(np.float32)
    r, g, b = im[..., 0], im[..., 1], im[..., 2]
    return g - 0.5 * (r + b) if name == "peg" else r - 0.5 * (g + b)


def coverage_profiles(image: np.ndarray, pts: np.ndarray) -> np.ndarray | None:
    """Object coverage along sampled profiles: pts (N, K, 2) [px], inside first, outside
    last -> (N, K) in about [0, 1], or None where a profile cannot be unmixed (NaN rows).

    Each sample's colour is unmixed as ``alpha * k * c_in + (1 - alpha) * c_out``: c_in is
    the object's colour direction just inside, c_out the colour just outside, and the
    brightness k is free, so the shading that darkens a curved object towards its
    silhouette (a cylinder's limbs) does not move the edge, as it does for a fixed
    colour threshold."""
    mx = pts[..., 0].astype(np.float32)
    my = pts[..., 1].astype(np.float32)
    rgb = np.stack(
        [
            cv2.remap(
                np.ascontiguousarray(image[..., ch]).astype(np.float32),
                mx,
                my,
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REPLICATE,
            )
            for ch in range(3)
        ],
        axis=-1,
    )  # (N, K, 3)
    c_in = rgb[:, 1:4].mean(axis=1)
    c_out = rgb[:, -4:-2].mean(axis=1)
    a = np.stack([c_in, -c_out], axis=2)  # (N, 3, 2): [k alpha, alpha] -> colour - c_out
    ata = np.einsum("nci,ncj->nij", a, a)
    det = ata[:, 0, 0] * ata[:, 1, 1] - ata[:, 0, 1] ** 2
    scale = (ata[:, 0, 0] * ata[:, 1, 1]) + 1e-9
    inv = np.stack(
        [np.stack([ata[:, 1, 1], -ata[:, 0, 1]], -1), np.stack([-ata[:, 1, 0], ata[:, 0, 0]], -1)],
        axis=1,
    ) / np.where(det > 0, det, np.inf)[:, None, None]
    rhs = np.einsum("nci,nkc->nki", a, rgb - c_out[:, None, :])  # (N, K, 2)
    sol = np.einsum("nij,nkj->nki", inv, rhs)
    alpha = sol[..., 1]
    alpha[det / scale < 0.05] = np.nan  # inside and outside colours (nearly) parallel
    return alpha


def refine_contour(
    contour: np.ndarray,
    score: np.ndarray,
    *,
    reach_px: float = 3.0,
    inward: float = 1.0,
    image: np.ndarray | None = None,
) -> np.ndarray:
    """Sub-pixel edge positions of a pixel contour (N, 2) of a closed region.

    Along each point's normal the ``score`` profile is sampled from ``reach_px`` inside
    to ``reach_px`` outside; the edge is where it crosses the midpoint of its inside
    and outside levels (50 % coverage). ``inward`` is +1 for an outer contour (region
    inside), -1 for a hole's contour. Points whose profile has no clear step keep their
    pixel position shifted half a pixel outwards (the pixel-centre bias of a mask)."""
    if len(contour) < 8:
        return contour.copy()
    c = contour.astype(np.float64)
    normal = outward_normals(c, inward=inward)
    offs = np.linspace(-reach_px, reach_px, int(4 * reach_px) + 1)
    pts = c[:, None, :] + offs[None, :, None] * normal[:, None, :]
    mx = pts[..., 0].astype(np.float32)
    my = pts[..., 1].astype(np.float32)
    prof = cv2.remap(score, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    inside = prof[:, :3].mean(axis=1)
    outside = prof[:, -3:].mean(axis=1)
    edge = np.abs(inside - outside) > 20.0  # a clear colour step across the contour
    prof = prof - 0.5 * (inside + outside)[:, None]  # > 0 inside, < 0 outside (or reversed)
    prof *= np.sign(inside - outside)[:, None]
    if image is not None:
        cov = coverage_profiles(image, pts)
        ok = np.isfinite(cov).all(axis=1)
        prof[ok] = cov[ok] - 0.5
    out = c + 0.5 * normal
    for i in np.nonzero(edge)[0]:
        p = prof[i]
        # the crossing from inside to outside nearest the pixel contour
        idx = np.nonzero((p[:-1] >= 0) & (p[1:] < 0))[0]
        if len(idx) == 0:
            continue
        j = idx[np.argmin(np.abs(offs[idx]))]
        t = p[j] / (p[j] - p[j + 1])
        off = offs[j] + t * (offs[j + 1] - offs[j])
        if abs(off) <= 1.5:
            out[i] = c[i] + off * normal[i]
    return out


def segment_object(
    image: np.ndarray, name: str, settings: PerceptionSettings, *, view: str = "?"
) -> ObjectMask:
    """Segment one object ('peg' or 'hole') in one RGB image; raises SegmentationError."""
    if name not in OBJECTS:
        raise ValueError(f"segment_object: object must be one of {OBJECTS}, got {name!r}")
    ranges = settings.peg_hsv if name == "peg" else settings.hole_hsv
    raw = clean_mask(hsv_mask(image, ranges), kernel_px=settings.morph_kernel_px)
    mask, area = largest_component(raw)
    if area < settings.min_area_px:
        raise SegmentationError(
            f"{name} not found in the {view} image (largest {name} component has {area} px "
            f"< min_area_px={settings.min_area_px}); check perception.{name}_hsv in the task "
            f"file and that the object is in view"
        )
    if settings.subpixel_contours:
        outer, inner = contours_of(mask)
        score = colour_score(image, name)
        outer = refine_contour(outer, score, inward=1.0, image=image)
        inner = [refine_contour(c, score, inward=-1.0, image=image) for c in inner]
    else:
        outer, inner = boundary_contours(mask)
    return ObjectMask(name=name, mask=mask, outer=outer, inner=inner, area_px=area)


def segment(image: np.ndarray, settings: PerceptionSettings, *, view: str = "?") -> dict:
    """Both objects in one view -> {'peg': ObjectMask, 'hole': ObjectMask}."""
    _check_image(image, f"segment({view})")
    return {n: segment_object(image, n, settings, view=view) for n in OBJECTS}


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two bool masks of equal shape."""
    a = a.astype(bool)
    b = b.astype(bool)
    if a.shape != b.shape:
        raise ValueError(f"iou: mask shapes differ: {a.shape} vs {b.shape}")
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else np.count_nonzero(a & b) / union
