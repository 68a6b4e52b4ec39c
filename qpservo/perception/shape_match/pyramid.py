"""Image side of the matcher: grey pyramid, gradients per level, bilinear sampling, eq. 2.

Coordinates are OpenCV's: pixel centres at integers, x right, y down; level L+1 is
``cv2.pyrDown`` of level L, so a level-0 point p sits at p / 2**L on level L.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

POLARITIES = ("same", "any", "global")


class ShapeMatchError(ValueError):
    """Bad input to the shape matcher (what was wrong and what to pass instead)."""


@dataclass(frozen=True)
class Level:
    """One pyramid level: gradients gx, gy (H, W) float32 [grey/px], the contrast threshold
    below which a pixel's direction is unknown, and this level's offset to level 0."""

    gx: np.ndarray
    gy: np.ndarray
    min_contrast: float
    scale: float  # level-0 px per level px (2**L)
    gxy: np.ndarray | None = None  # (H * W, 2) float32, both gradients for one gather

    def __post_init__(self):
        if self.gxy is None:
            object.__setattr__(self, "gxy", np.stack([self.gx, self.gy], -1).reshape(-1, 2))


def to_grey(image: np.ndarray) -> np.ndarray:
    """uint8 grey (H, W) or RGB (H, W, 3) -> float32 grey (H, W)."""
    a = np.asarray(image)
    if a.dtype != np.uint8:
        raise ShapeMatchError(f"shape match: the image must be uint8, got {a.dtype}")
    if a.ndim == 3 and a.shape[2] == 3:
        return cv2.cvtColor(a, cv2.COLOR_RGB2GRAY).astype(np.float32)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim != 2:
        raise ShapeMatchError(f"shape match: expected (H, W) or (H, W, 3), got {a.shape}")
    return a.astype(np.float32)


def gradients(grey: np.ndarray, *, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Scharr gradients [grey/px] of the image smoothed by a Gaussian of `sigma` [px]."""
    g = cv2.GaussianBlur(grey, (0, 0), sigma) if sigma > 0 else grey
    gx = cv2.Scharr(g, cv2.CV_32F, 1, 0, scale=1.0 / 32.0)
    gy = cv2.Scharr(g, cv2.CV_32F, 0, 1, scale=1.0 / 32.0)
    return gx, gy


def auto_contrast(gx: np.ndarray, gy: np.ndarray) -> float:
    """A noise-level threshold on the gradient magnitude: 3x its median (most of a frame is
    flat), at least 1 grey/px and at most a quarter of its 99th percentile."""
    m = np.hypot(gx[::4, ::4], gy[::4, ::4])
    med, p99 = np.percentile(m, [50, 99])
    return float(np.clip(3.0 * med, 1.0, max(1.0, 0.25 * p99)))


def build_pyramid(grey: np.ndarray, levels: int, *, min_contrast: float | None) -> list[Level]:
    """Gradient levels 0..levels-1 of a float32 grey image."""
    out = []
    img = grey
    for lv in range(levels):
        if lv > 0:
            img = cv2.pyrDown(img)
        if min(img.shape) < 4:
            break
        gx, gy = gradients(img, sigma=1.0 if lv == 0 else 0.7)
        thr = auto_contrast(gx, gy) if min_contrast is None else float(min_contrast) / 2**lv
        out.append(Level(gx, gy, thr, float(2**lv)))
    return out


def bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sample img (H, W) at float coordinates x, y (any equal shapes); -> (values, inside)."""
    h, w = img.shape
    inside = (x >= 0) & (y >= 0) & (x <= w - 1) & (y <= h - 1)
    xc = np.clip(x, 0, w - 1.001)
    yc = np.clip(y, 0, h - 1.001)
    x0 = xc.astype(np.int32)
    y0 = yc.astype(np.int32)
    fx = xc - x0
    fy = yc - y0
    flat = img.ravel()
    i = y0 * w + x0
    v = (flat[i] * (1 - fx) + flat[i + 1] * fx) * (1 - fy) + (
        flat[i + w] * (1 - fx) + flat[i + w + 1] * fx
    ) * fy
    return v, inside


def sample_gradient(level: Level, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear gradient (..., 2) at points (..., 2) of this level, and inside (...)."""
    h, w = level.gx.shape
    x, y = pts[..., 0], pts[..., 1]
    inside = (x >= 0) & (y >= 0) & (x <= w - 1) & (y <= h - 1)
    xc = np.clip(x, 0, w - 1.001).astype(np.float32)
    yc = np.clip(y, 0, h - 1.001).astype(np.float32)
    x0, y0 = xc.astype(np.int32), yc.astype(np.int32)
    fx, fy = (xc - x0)[..., None], (yc - y0)[..., None]
    i = y0 * w + x0
    g = level.gxy
    assert g is not None
    top = g[i] + (g[i + 1] - g[i]) * fx
    bot = g[i + w] + (g[i + w + 1] - g[i + w]) * fx
    return top + (bot - top) * fy, inside


def score(level: Level, pts: np.ndarray, dirs: np.ndarray, polarity: str) -> np.ndarray:
    """Eq. 2: the mean cosine between template directions dirs (..., N, 2) (unit) and the
    image gradient at pts (..., N, 2); points outside or below contrast count 0. -> (...)."""
    g, inside = sample_gradient(level, pts)
    mag = np.hypot(g[..., 0], g[..., 1])
    ok = inside & (mag > level.min_contrast)
    norm = np.maximum(mag, 1e-12)
    c = np.where(ok, (g[..., 0] * dirs[..., 0] + g[..., 1] * dirs[..., 1]) / norm, 0.0)
    if polarity == "any":
        return np.abs(c).mean(axis=-1)
    s = c.mean(axis=-1)
    return np.abs(s) if polarity == "global" else s
