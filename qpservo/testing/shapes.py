"""Synthetic 2D shapes rendered at a known sub-pixel pose (shape-matching tests and bench).

A :class:`Shape` is a set of closed polygons in its own frame [px] (outer boundary first,
then holes), centred near the origin. :func:`render` draws it at a :class:`Pose` into a
grey or RGB uint8 image by exact area coverage (analytic along x, 32 sub-rows per pixel
along y), under a lighting gradient, an exposure factor, sensor noise, blur and an
optional occluder. The pose convention is the matcher's: a shape point p lands at
t + R(angle) diag(sx, sy) p, R acting on (x right, y down) pixel coordinates, pixel
centres at integer coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Shape:
    """Closed polygons (K_i, 2) [px] in the shape frame: outer boundary, then holes."""

    name: str
    contours: tuple[np.ndarray, ...]


@dataclass(frozen=True)
class Pose:
    """Where a shape lands: t = (x, y) [px], angle [deg], scales along the shape's axes."""

    x: float
    y: float
    angle_deg: float = 0.0
    scale_x: float = 1.0
    scale_y: float = 1.0

    def matrix(self) -> np.ndarray:
        """A = R(angle) diag(scale_x, scale_y), (2, 2)."""
        a = np.radians(self.angle_deg)
        r = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        return r @ np.diag([self.scale_x, self.scale_y])

    def apply(self, p: np.ndarray) -> np.ndarray:
        """Shape points (K, 2) -> image points (K, 2) [px]."""
        return np.asarray(p, float) @ self.matrix().T + np.array([self.x, self.y])


def _circle(r: float, n: int, a0: float = 0.0, a1: float = 2 * np.pi) -> np.ndarray:
    a = np.linspace(a0, a1, n, endpoint=False)
    return np.column_stack([r * np.cos(a), r * np.sin(a)])


def ring(r_out: float = 72.0, r_in: float = 46.0, *, n: int = 720) -> Shape:
    """A plain ring (annulus): circularly symmetric, its rotation is unobservable."""
    return Shape("ring", (_circle(r_out, n), _circle(r_in, n)[::-1]))


def keyed_ring(
    r_out: float = 72.0,
    r_in: float = 46.0,
    *,
    key_width: float = 14.0,
    key_depth: float = 10.0,
    kind: str = "notch",
    n: int = 720,
) -> Shape:
    """A ring with a rectangular key on its outer edge at angle 0 (+x).

    kind "notch" cuts the key into the ring, "tab" adds it outside.
    """
    if kind not in ("notch", "tab"):
        raise ValueError(f"keyed_ring: kind must be 'notch' or 'tab', got {kind!r}")
    a0 = np.arcsin(key_width / (2 * r_out))
    arc = _circle(r_out, n, a0, 2 * np.pi - a0)
    xc = r_out * np.cos(a0)
    xk = r_out - key_depth if kind == "notch" else r_out + key_depth
    h = key_width / 2
    key = np.array([[xc, -h], [xk, -h], [xk, h], [xc, h]])
    outer = np.vstack([arc, key])
    return Shape(f"keyed_ring_{kind}", (outer, _circle(r_in, n)[::-1]))


def hinged_ring(
    r_out: float = 51.0,
    r_in: float = 33.0,
    *,
    block: tuple[float, float] = (56.0, 77.0),
    half_width: float = 13.0,
    n: int = 720,
) -> Shape:
    """A ring with a separate rectangular block beside it at +x (from block[0] to block[1]
    along x, +-half_width across), the refuelling port's top face (ring + hinge) in the
    proportions of its desired view; the block's edges are ~6 % of the edge points."""
    x0, x1, h = block[0], block[1], half_width
    hinge = np.array([[x0, -h], [x1, -h], [x1, h], [x0, h]])
    return Shape("hinged_ring", (_circle(r_out, n), _circle(r_in, n)[::-1], hinge))


def bracket(size: float = 60.0) -> Shape:
    """An L-shaped plate with a round hole: a generic shape with no symmetry."""
    s = size
    outer = np.array(
        [[-s, -s], [s, -s], [s, -0.2 * s], [-0.1 * s, -0.2 * s], [-0.1 * s, s], [-s, s]]
    )
    hole = _circle(0.25 * s, 180)[::-1] + np.array([-0.55 * s, -0.6 * s])
    return Shape("bracket", (outer, hole))


@dataclass(frozen=True)
class Lighting:
    """How a frame is lit and imaged (grey levels 0..255 before exposure)."""

    background: float = 70.0
    foreground: float = 185.0
    hole: float = 30.0  # what shows through the shape's holes
    gradient: float = 0.0  # relative brightness change across the image width (0.6 = +-30 %)
    exposure: float = 1.0  # multiplies everything (0.2 = the dark regime)
    noise_sigma: float = 2.0  # grey levels, after exposure
    blur_sigma: float = 0.0  # px, optical blur
    occlusion: float = 0.0  # fraction of the shape's bounding box covered (0.25 = a quarter)
    occluder: float = 120.0  # occluder grey level
    invert: bool = False  # dark shape on a bright background (polarity)


def coverage(
    shape: Shape, pose: Pose, size: tuple[int, int], *, supersample: int = 32
) -> np.ndarray:
    """Area coverage of the shape's region (holes excluded, even-odd rule) per pixel,
    (H, W) float32 in [0, 1]. Exact along x (each sub-row's spans are integrated over the
    pixels analytically), midpoint-sampled at `supersample` sub-rows per pixel along y."""
    w, h = size
    polys = [pose.apply(c) for c in shape.contours]
    out = np.zeros((h, w), np.float32)
    y_lo = max(int(np.floor(min(p[:, 1].min() for p in polys))) - 1, 0)
    y_hi = min(int(np.ceil(max(p[:, 1].max() for p in polys))) + 2, h)
    if y_hi <= y_lo:
        return out
    f = supersample
    ys = y_lo - 0.5 + (np.arange((y_hi - y_lo) * f) + 0.5) / f  # sub-row centres
    a = np.vstack(polys)
    b = np.vstack([np.roll(p, -1, axis=0) for p in polys])
    lo, hi = np.minimum(a[:, 1], b[:, 1]), np.maximum(a[:, 1], b[:, 1])
    # sub-rows i with ys[i] in [lo, hi) for each edge: ys[i] = y0 + (i + 0.5) / f
    y0 = y_lo - 0.5
    i0 = np.ceil((lo - y0) * f - 0.5).astype(np.int64)
    i1 = np.ceil((hi - y0) * f - 0.5).astype(np.int64)
    i0, i1 = np.clip(i0, 0, len(ys)), np.clip(i1, 0, len(ys))
    n = np.maximum(i1 - i0, 0)
    e = np.repeat(np.arange(len(a)), n)
    row = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n) + np.repeat(i0, n)
    t = (ys[row] - a[e, 1]) / (b[e, 1] - a[e, 1])
    x = a[e, 0] + t * (b[e, 0] - a[e, 0])
    order = np.lexsort((x, row))
    row, x = row[order], x[order]
    first = np.r_[0, np.flatnonzero(np.diff(row)) + 1]
    rank = np.arange(len(row)) - np.repeat(first, np.diff(np.r_[first, len(row)]))
    sign = np.where(rank % 2 == 1, 1.0, -1.0)  # exits +, entries -
    xc = np.clip(x, -0.5, w - 0.5)
    k = np.floor(xc + 0.5).astype(np.int64)
    frac = xc + 0.5 - k
    width = w + 2
    diff = np.zeros(len(ys) * width)
    np.add.at(diff, row * width + k, sign * (frac - 1.0))
    np.add.at(diff, row * width + k + 1, -sign * frac)
    cov = np.cumsum(diff.reshape(len(ys), width), axis=1)[:, :w]
    out[y_lo:y_hi] = cov.reshape(y_hi - y_lo, f, w).mean(axis=1)
    return np.clip(out, 0.0, 1.0)


def _filled(shape: Shape, pose: Pose, size, supersample, idx) -> np.ndarray:
    return coverage(Shape("", (shape.contours[idx],)), pose, size, supersample=supersample)


def render(
    shape: Shape,
    pose: Pose,
    *,
    size: tuple[int, int] = (640, 480),
    lighting: Lighting = Lighting(),
    rgb: bool = False,
    seed: int = 0,
    supersample: int = 32,
) -> np.ndarray:
    """The shape at `pose` in a (H, W) grey or (H, W, 3) RGB uint8 image (size = (W, H))."""
    w, h = size
    rng = np.random.default_rng(seed)
    lt = lighting
    region = coverage(shape, pose, size, supersample=supersample)
    holes = np.zeros_like(region)
    for i in range(1, len(shape.contours)):
        holes += _filled(shape, pose, size, supersample, i)
    holes = np.clip(holes, 0.0, 1.0)
    fg, bg, hl = lt.foreground, lt.background, lt.hole
    if lt.invert:
        fg, bg, hl = 255 - fg, 255 - bg, 255 - hl
    # the metal face is not flat-shaded: a soft radial sheen around the centre
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    sheen = 1.0 + 0.08 * np.cos((xx - pose.x) / 23.0) * np.cos((yy - pose.y) / 31.0)
    img = bg * (1 - region - holes) + fg * sheen * region + hl * holes
    if lt.occlusion > 0:
        occ = _occluder(shape, pose, size, lt.occlusion, supersample)
        img = img * (1 - occ) + lt.occluder * occ
    ramp = 1.0 + lt.gradient * ((xx / max(w - 1, 1)) - 0.5) + 0.3 * lt.gradient * (yy / h - 0.5)
    img = img * ramp * lt.exposure
    if lt.blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), lt.blur_sigma)
    if rgb:
        img = np.dstack([img * 0.95, img, img * 0.9])
    img = img + rng.normal(0.0, lt.noise_sigma, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def _occluder(shape: Shape, pose: Pose, size, fraction: float, supersample: int) -> np.ndarray:
    """A rectangle covering `fraction` of the shape's bounding box from the corner opposite
    the shape's +x axis (so the key of a keyed ring stays visible)."""
    pts = pose.apply(shape.contours[0])
    lo, hi = pts.min(0) - 3, pts.max(0) + 3
    d = pose.apply(np.array([[1.0, 0.0]]))[0] - np.array([pose.x, pose.y])
    toward = d < 0  # per axis: the occluder's corner is on the side away from the key
    corner = np.where(toward, hi, lo)
    inner = corner + np.where(toward, -1.0, 1.0) * np.sqrt(fraction) * (hi - lo)
    a, b = np.minimum(corner, inner), np.maximum(corner, inner)
    rect = np.array([[a[0], a[1]], [b[0], a[1]], [b[0], b[1]], [a[0], b[1]]])
    return coverage(Shape("occluder", (rect,)), Pose(0, 0), size, supersample=supersample)


def ragged_mask(
    shape: Shape, pose: Pose, *, size=(640, 480), regime: str = "bright", seed: int = 0
) -> np.ndarray:
    """A segmentation-like mask (H, W) bool: in "bright" light it overflows the part in
    blobs along the rim, in "dark" light it loses blocks (the paper's fig. 2)."""
    rng = np.random.default_rng(seed)
    mask = (coverage(shape, pose, size, supersample=4) > 0.5).astype(np.uint8)
    outer = pose.apply(shape.contours[0])
    scale = np.sqrt(abs(np.linalg.det(pose.matrix())))
    for _ in range(6 if regime == "bright" else 8):
        p = outer[rng.integers(len(outer))]
        r = int(rng.uniform(4, 9) * scale)
        if regime == "bright":
            cv2.circle(mask, (int(round(p[0])), int(round(p[1]))), r, 1, -1)
        else:
            q = p + rng.normal(0, 3, 2)
            x0, y0 = int(q[0] - r), int(q[1] - r)
            mask[max(y0, 0) : max(y0 + 2 * r, 0), max(x0, 0) : max(x0 + 2 * r, 0)] = 0
    if regime == "bright":
        return cv2.dilate(mask, np.ones((3, 3), np.uint8)) > 0
    return mask.astype(bool)
