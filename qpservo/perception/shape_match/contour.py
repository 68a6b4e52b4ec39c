"""Template side: sub-pixel edge contours of a mask (and of an image along a mask).

A contour is an ordered (K, 2) array of points on the 0.5 iso-line of the (slightly
smoothed) mask, with unit normals (K, 2) pointing into the mask: the gradient direction
of an image where the masked object is brighter than its surroundings.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from qpservo.perception.shape_match.pyramid import ShapeMatchError, bilinear, gradients
from qpservo.perception.shape_match.region import signed_area

CORNER_TURN_DEG = 20.0  # a point whose normal turns more than this over +-2 points


@dataclass(frozen=True)
class EdgeContour:
    """One closed contour: points (K, 2) [px], unit normals (K, 2), is it a hole."""

    points: np.ndarray
    normals: np.ndarray
    hole: bool
    corner: np.ndarray | None = None  # (K,) bool: near a corner (normal unreliable)
    # (K, 2) the region's boundary: the 0.5 iso-line of the unsmoothed (bilinear) mask,
    # offset along the normals so that the boundaries' polygons have the mask's own area
    # (``_area_true``; the iso-line alone lies ~0.01-0.02 px outside a curved boundary:
    # a ring's polygon +0.14 %); the smoothed iso-line that the matching uses is pulled in
    # by ~sigma^2 / 2r on curves and rounds the corners; None: the points themselves
    boundary: np.ndarray | None = None


def as_coverage(mask: np.ndarray) -> np.ndarray:
    """bool / uint8 (0 or 255) / float [0, 1] mask (H, W) -> float32 coverage in [0, 1]."""
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ShapeMatchError(f"shape model: the mask must be (H, W), got shape {m.shape}")
    if m.dtype == bool:
        return m.astype(np.float32)
    m = m.astype(np.float32)
    if m.max() > 1.0:
        m = m / 255.0
    if m.max() <= 0.5 or m.min() >= 0.5:
        raise ShapeMatchError("shape model: the mask is empty or full; pass the object's region")
    return np.clip(m, 0.0, 1.0)


def _normals(gx: np.ndarray, gy: np.ndarray, pts: np.ndarray) -> np.ndarray:
    nx, _ = bilinear(gx, pts[:, 0], pts[:, 1])
    ny, _ = bilinear(gy, pts[:, 0], pts[:, 1])
    n = np.column_stack([nx, ny])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def _to_isoline(smooth: np.ndarray, gx, gy, pts: np.ndarray) -> np.ndarray:
    """Move pixel-centre points along their normals onto the 0.5 level of `smooth`."""
    n = _normals(gx, gy, pts)
    s = np.linspace(-2.5, 2.5, 21)
    q = pts[:, None, :] + s[None, :, None] * n[:, None, :]
    v, _ = bilinear(smooth, q[..., 0], q[..., 1])
    d = v - 0.5  # increases along the normal (into the mask)
    cross = (d[:, :-1] < 0) & (d[:, 1:] >= 0)
    k = np.where(cross.any(1), np.argmax(cross, axis=1), 10)
    i = np.arange(len(pts))
    d0, d1 = d[i, k], d[i, k + 1]
    t = np.where(d1 > d0, -d0 / np.maximum(d1 - d0, 1e-12), 0.5)
    off = s[k] + np.clip(t, 0, 1) * (s[1] - s[0])
    return pts + off[:, None] * n


def mask_contours(mask: np.ndarray, *, min_length_px: float = 12.0) -> list[EdgeContour]:
    """Sub-pixel contours of a mask's region boundaries (outer boundaries and holes)."""
    cov = as_coverage(mask)
    smooth = cv2.GaussianBlur(cov, (0, 0), 1.0)
    gx, gy = gradients(cov, sigma=1.0)
    binary = (cov > 0.5).astype(np.uint8)
    found, hier = cv2.findContours(binary, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    out = []
    skipped_px2 = 0.0  # the signed area of the contours too short to keep
    for c, h in zip(found, hier[0], strict=True):
        pts = c.reshape(-1, 2).astype(np.float64)
        if len(pts) < min_length_px:
            skipped_px2 += cv2.contourArea(c) * (-1.0 if h[3] >= 0 else 1.0)
            continue
        p = pts
        for _ in range(3):  # project, re-estimate the normal there, project again
            p = _to_isoline(smooth, gx, gy, p)
        n = _normals(gx, gy, p)
        smooth_turn = np.sum(np.roll(n, 2, axis=0) * np.roll(n, -2, axis=0), axis=1)
        keep = smooth_turn > np.cos(np.radians(CORNER_TURN_DEG))
        boundary = _to_isoline(cov, gx, gy, p)
        out.append(EdgeContour(p, n, hole=bool(h[3] >= 0), corner=~keep, boundary=boundary))
    if not out:
        raise ShapeMatchError(
            f"shape model: no contour of at least {min_length_px} px in the mask; "
            "pass a larger region or lower min_length_px"
        )
    return _area_true(out, float(cov.sum()) - skipped_px2)


#: the largest boundary offset :func:`_area_true` applies [px] (a larger one means the mask
#: is not a coverage of this region: left as measured)
MAX_AREA_OFFSET_PX = 0.5


def _area_true(contours: list[EdgeContour], area_px2: float) -> list[EdgeContour]:
    """The contours with their boundaries moved along the inward normals by one offset
    delta [px] so that the region (outer boundaries minus holes) has area ``area_px2`` (the
    mask's coverage): delta = (A_polygons - area) / perimeter, to first order. The 0.5
    iso-line of a bilinear coverage lies outside a curved boundary by ~0.01-0.02 px, which
    would carry into every matched region's area (a ring +0.14 %)."""
    bounds = [c.boundary for c in contours if c.boundary is not None]
    if len(bounds) != len(contours):
        return contours
    a = sum(
        abs(signed_area(b)) * (-1.0 if c.hole else 1.0)
        for b, c in zip(bounds, contours, strict=True)
    )
    per = sum(float(np.linalg.norm(np.roll(b, -1, axis=0) - b, axis=1).sum()) for b in bounds)
    delta = (a - area_px2) / per if per > 0 else 0.0
    if not abs(delta) <= MAX_AREA_OFFSET_PX:
        return contours
    return [
        replace(c, boundary=b + delta * c.normals) for b, c in zip(bounds, contours, strict=True)
    ]


def snap_to_image(
    contours: list[EdgeContour], grey: np.ndarray, *, search_px: float = 3.0, min_contrast: float
) -> list[EdgeContour]:
    """Move each mask contour point to the image's gradient maximum along its normal
    (within +-search_px) and take the image's gradient direction there. Points where the
    image has no edge of at least `min_contrast` [grey/px] are dropped."""
    gx, gy = gradients(grey, sigma=1.0)
    out = []
    for c in contours:
        s = np.arange(-search_px, search_px + 0.5, 0.5)
        q = c.points[:, None, :] + s[None, :, None] * c.normals[:, None, :]
        ax, _ = bilinear(gx, q[..., 0], q[..., 1])
        ay, _ = bilinear(gy, q[..., 0], q[..., 1])
        mag = np.abs(ax * c.normals[:, None, 0] + ay * c.normals[:, None, 1])
        k = np.clip(np.argmax(mag[:, 1:-1], axis=1) + 1, 1, len(s) - 2)
        i = np.arange(len(k))
        m0, m1, m2 = mag[i, k - 1], mag[i, k], mag[i, k + 1]
        den = m0 - 2 * m1 + m2
        frac = np.where(den < 0, 0.5 * (m0 - m2) / np.where(den < 0, den, -1.0), 0.0)
        off = s[k] + np.clip(frac, -0.5, 0.5) * (s[1] - s[0])
        p = c.points + off[:, None] * c.normals
        g = np.column_stack([bilinear(gx, p[:, 0], p[:, 1])[0], bilinear(gy, p[:, 0], p[:, 1])[0]])
        norm = np.linalg.norm(g, axis=1)
        keep = norm > min_contrast
        if keep.sum() >= 8:
            corner = None if c.corner is None else c.corner[keep]
            out.append(EdgeContour(p[keep], g[keep] / norm[keep, None], c.hole, corner))
    if not out:
        raise ShapeMatchError(
            "shape model: the image shows no edge along the mask's contour; check that the "
            "mask belongs to this image or lower min_contrast"
        )
    return out
