"""Segmenting the refuelling port's top face: the ``Segmenter`` interface and a classical
baseline.

A segmenter maps an RGB image to named masks, boolean or soft (float weights in [0, 1]);
for the port, ``"port_top"`` is the region O whose moments the eye-in-hand servo uses
(the steel ring between its two edge contours, plus the flap's hinge block when there is
one), ``"ring"`` the ring alone (both boolean), ``"port_top_soft"`` the region with each
boundary pixel weighted by the fraction of it the region covers (its moments follow
sub-pixel motion smoothly, where a binary mask's area moves in steps; the servo
prefers it when present). The learned segmenter (its own issue) implements the same
protocol.

The classical baseline: steel is bright and unsaturated against the painted panel, the
opening is dark. Threshold in HSV (``S <= max_saturation``, ``V >= min_value``), keep
the largest component that has a hole (the ring: its outer contour encloses the dark
opening), fill nothing else; then add the bright components within one ring radius of
the ring's outer contour (the hinge). Coverage of a boundary pixel: its colour
unmixed between the local region colour and the local background colour (box-filtered
means of the pixels inside / outside the region nearby).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import cv2
import numpy as np


@runtime_checkable
class Segmenter(Protocol):
    def segment(self, image_rgb: np.ndarray) -> dict[str, np.ndarray]:
        """Named (H, W) bool masks of an (H, W, 3) uint8 RGB image."""
        ...


class SegmentationFailed(RuntimeError):
    """No port found in the image (what was looked for is in the message)."""


@dataclass(frozen=True)
class ClassicalPortSegmenter:
    max_saturation: float = 0.25  # steel: S <= this (HSV, 0..1)
    min_value: float = 0.35  # steel: V >= this (0..1)
    min_area_px: int = 200

    @classmethod
    def from_settings(cls, s) -> ClassicalPortSegmenter:
        return cls(s.max_saturation, s.min_value, s.min_area_px)

    def steel(self, image_rgb: np.ndarray) -> np.ndarray:
        """(H, W) bool: bright, unsaturated pixels."""
        hsv = cv2.cvtColor(np.ascontiguousarray(image_rgb), cv2.COLOR_RGB2HSV)
        s, v = hsv[..., 1] / 255.0, hsv[..., 2] / 255.0
        return (s <= self.max_saturation) & (v >= self.min_value)

    def segment(self, image_rgb: np.ndarray) -> dict[str, np.ndarray]:
        img = np.asarray(image_rgb)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"expected an (H, W, 3) uint8 RGB image, got {img.shape} {img.dtype}")
        steel = self.steel(img).astype(np.uint8)
        contours, hier = cv2.findContours(steel, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
        if hier is None:
            raise SegmentationFailed("no bright unsaturated (steel) region in the image")
        hier = hier[0]
        best, best_area = -1, 0.0
        for i, c in enumerate(contours):
            child = hier[i][2]
            if hier[i][3] != -1 or child == -1:  # outer contours that have a hole
                continue
            area = cv2.contourArea(c)
            hole = max(cv2.contourArea(contours[k]) for k in _children(hier, i))
            if area >= self.min_area_px and hole > 0.15 * area and area > best_area:
                best, best_area = i, area
        if best < 0:
            raise SegmentationFailed(
                "no ring-shaped steel region (a bright outer contour around a dark opening) "
                f"of at least {self.min_area_px} px"
            )
        h, w = steel.shape
        ring = np.zeros((h, w), np.uint8)
        cv2.drawContours(ring, contours, best, 1, thickness=cv2.FILLED)
        ring = ring.astype(bool) & steel.astype(bool)  # the opening is not steel
        top = ring | self._hinge(steel, contours[best], ring)
        return {"port_top": top, "ring": ring, "port_top_soft": coverage(img, top)}

    def _hinge(self, steel: np.ndarray, outer: np.ndarray, ring: np.ndarray) -> np.ndarray:
        """Steel components other than the ring, 1-50 % of its area, whose centroid lies
        within two ring radii of the ring's centre."""
        (cx, cy), r = cv2.minEnclosingCircle(outer)
        rest = (steel.astype(bool) & ~ring).astype(np.uint8)
        n, lab, stats, cent = cv2.connectedComponentsWithStats(rest, connectivity=8)
        out = np.zeros(steel.shape, bool)
        for k in range(1, n):
            area = stats[k, cv2.CC_STAT_AREA]
            if area < 0.01 * ring.sum() or area > 0.5 * ring.sum():
                continue
            if np.hypot(cent[k, 0] - cx, cent[k, 1] - cy) < 2.0 * r:
                out |= lab == k
        return out


def coverage(image_rgb: np.ndarray, mask: np.ndarray, *, window: int = 7) -> np.ndarray:
    """(H, W) float in [0, 1]: the fraction of each pixel the region ``mask`` covers.
    Inside (2 px from the boundary) 1, outside 0; on the boundary band, the pixel's colour
    ``c`` unmixed between the local region colour ``f`` and background colour ``b``:
    ``((c - b) . (f - b)) / |f - b|^2``, clipped (a blurred edge is a linear blend)."""
    k = np.ones((3, 3), np.uint8)
    m = mask.astype(np.uint8)
    inner = cv2.erode(m, k, iterations=2).astype(np.float32)
    outer = 1.0 - cv2.dilate(m, k, iterations=2).astype(np.float32)
    img = np.asarray(image_rgb, np.float32)
    out = inner.copy()
    band = (inner == 0) & (outer == 0)
    if not band.any():
        return out.astype(float)

    def local_mean(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = cv2.boxFilter(w, -1, (window, window), normalize=False)
        s = cv2.boxFilter(img * w[..., None], -1, (window, window), normalize=False)
        return s / np.maximum(n, 1e-6)[..., None], n

    f, nf = local_mean(inner)
    b, nb = local_mean(outer)
    c, fb, bb = img[band], f[band], b[band]
    d = fb - bb
    dd = np.einsum("ij,ij->i", d, d)
    a = np.einsum("ij,ij->i", c - bb, d) / np.maximum(dd, 1e-6)
    hard = mask[band].astype(np.float32)
    ok = (nf[band] > 0) & (nb[band] > 0) & (dd > 400.0)  # contrast of >= 20 grey levels
    out[band] = np.where(ok, np.clip(a, 0.0, 1.0), hard)
    return out.astype(float)


def _children(hier: np.ndarray, i: int) -> list[int]:
    out, k = [], hier[i][2]
    while k != -1:
        out.append(k)
        k = hier[k][0]
    return out
