"""Raw and central moments of a planar region up to order 3.

A region is given either as polygon contours (exact moments by Green's theorem, any
vertex order, holes as further contours) or as a binary mask (sums over the set pixels,
the convention of ``cv2.moments``: column = x, row = y), optionally mapped to normalised
image coordinates through the intrinsics ``K``.

Example::

    m = Moments.from_polygon(xy)                 # xy (n, 2), either orientation
    ring = Moments.from_polygon([outer, inner])  # a region with a hole
    m.m00, m.xg, m.mu20, m.m(2, 1), m.mu(3, 0)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from math import comb

import numpy as np

ORDER = 3
#: the (i, j) index pairs of the raw moments kept, i + j <= ORDER
INDICES: tuple[tuple[int, int], ...] = tuple(
    (i, k - i) for k in range(ORDER + 1) for i in range(k, -1, -1)
)


class RegionError(ValueError):
    """A region whose moments cannot be computed (empty, degenerate, malformed)."""


def _polygon_raw(xy: np.ndarray) -> dict[tuple[int, int], float]:
    """Signed raw moments of one closed polygon (n, 2) (positive when counter-clockwise in
    the (x, y) plane), by Green's theorem over its edges (Steger 1996, exact)."""
    x0, y0 = xy[:, 0], xy[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    cross = x0 * y1 - x1 * y0
    out = {}
    for p, q in INDICES:
        acc = np.zeros_like(x0)
        for i in range(p + 1):
            for j in range(q + 1):
                c = comb(i + j, i) * comb(p + q - i - j, q - j)
                acc += c * x0 ** (p - i) * x1**i * y0 ** (q - j) * y1**j
        norm = (p + q + 2) * (p + q + 1) * comb(p + q, p)
        out[(p, q)] = float(np.sum(cross * acc) / norm)
    return out


def _inside(point: np.ndarray, poly: np.ndarray) -> bool:
    """Even-odd test of a point against a closed polygon (n, 2)."""
    x, y = point
    xs, ys = poly[:, 0], poly[:, 1]
    xn, yn = np.roll(xs, -1), np.roll(ys, -1)
    crosses = (ys > y) != (yn > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xi = xs + (y - ys) * (xn - xs) / (yn - ys)
    return bool(np.count_nonzero(crosses & (x < xi)) % 2)


def _as_contours(contours) -> list[np.ndarray]:
    if isinstance(contours, np.ndarray) and contours.ndim == 2:
        polys = [np.asarray(contours, float)]
    elif isinstance(contours, np.ndarray) and contours.ndim == 3:
        polys = [np.asarray(c, float) for c in contours]
    else:
        seq = list(contours)
        if seq and np.ndim(seq[0]) == 1:  # a list of vertices
            polys = [np.asarray(seq, float)]
        else:
            polys = [np.asarray(c, float).reshape(-1, 2) for c in seq]
    if not polys:
        raise RegionError("no contour given: pass one polygon (n, 2) or a list of them")
    for k, p in enumerate(polys):
        if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 3 or not np.all(np.isfinite(p)):
            raise RegionError(
                f"contour {k}: need (n >= 3, 2) finite vertices, got shape {p.shape}; "
                "pass one polygon (n, 2) or a list of them (outer contours and holes)"
            )
    return polys


@dataclass(frozen=True)
class Moments:
    """Raw moments ``m(i, j)`` (i + j <= 3) of a region; central moments derived.

    Units: the coordinates' (pixels, or normalised image coordinates)."""

    raw: dict[tuple[int, int], float]

    def __post_init__(self) -> None:
        missing = [ij for ij in INDICES if ij not in self.raw]
        if missing:
            raise RegionError(f"raw moments missing for {missing}")
        if not self.raw[(0, 0)] > 0:
            raise RegionError(f"the region is empty (m00 = {self.raw[(0, 0)]:g})")

    # ------------------------------------------------------------ construction
    @classmethod
    def from_polygon(cls, contours: np.ndarray | Sequence[np.ndarray]) -> Moments:
        """Exact moments of a polygonal region. ``contours``: one polygon (n, 2) or a list
        of polygons; a contour lying inside an odd number of others is a hole. Each
        contour may be in either orientation (not closed: the last vertex joins the
        first)."""
        polys = _as_contours(contours)
        total = dict.fromkeys(INDICES, 0.0)
        for k, p in enumerate(polys):
            raw = _polygon_raw(p)
            sign = 1.0 if raw[(0, 0)] >= 0 else -1.0
            depth = sum(_inside(p[0], other) for j, other in enumerate(polys) if j != k)
            sign *= -1.0 if depth % 2 else 1.0
            for ij in INDICES:
                total[ij] += sign * raw[ij]
        return cls(total)

    @classmethod
    def from_mask(cls, mask: np.ndarray, K: np.ndarray | None = None) -> Moments:
        """Moments of a mask (H, W): boolean, or soft (float weights in [0, 1], e.g. the
        coverage of edge pixels, which makes the moments vary smoothly with sub-pixel
        motion). Without ``K``: pixel indices as coordinates (x = column, y = row), sums
        over the pixels weighted by the mask, as ``cv2.moments``. With ``K`` (3, 3):
        normalised coordinates ``[x, y, 1] ~ K^-1 [u, v, 1]``, each pixel weighing its
        area ``|det K^-1|`` too (so m00 is the area in normalised units)."""
        mask = np.asarray(mask)
        if mask.ndim != 2:
            raise RegionError(f"mask must be 2-D (H, W), got shape {mask.shape}")
        rows, cols = np.nonzero(mask)
        if rows.size == 0:
            raise RegionError("the mask is empty: no region to take moments of")
        wts = np.ones(rows.size) if mask.dtype == bool else mask[rows, cols].astype(float)
        if np.any(wts < 0) or not np.all(np.isfinite(wts)):
            raise RegionError("mask weights must be finite and non-negative")
        u, v = cols.astype(float), rows.astype(float)
        w = 1.0
        if K is not None:
            Ki = np.linalg.inv(np.asarray(K, float))
            pts = Ki @ np.vstack([u, v, np.ones_like(u)])
            u, v = pts[0] / pts[2], pts[1] / pts[2]
            w = abs(float(np.linalg.det(Ki[:2, :2])))
        # centre first (numerically better), then shift back exactly
        tot = float(wts.sum())
        uc, vc = float(wts @ u) / tot, float(wts @ v) / tot
        du, dv = u - uc, v - vc
        cen = {(i, j): w * float(wts @ (du**i * dv**j)) for i, j in INDICES}
        return cls(_shift(cen, uc, vc))

    # ------------------------------------------------------------ access
    def m(self, i: int, j: int) -> float:
        """Raw moment ``m_ij = int x^i y^j`` (i + j <= 3)."""
        if (i, j) not in self.raw:
            raise KeyError(f"raw moment m({i}, {j}) not kept (orders up to {ORDER})")
        return self.raw[(i, j)]

    def mu(self, i: int, j: int) -> float:
        """Central moment ``mu_ij = int (x - xg)^i (y - yg)^j`` (i + j <= 3)."""
        if (i, j) not in self.raw:
            raise KeyError(f"central moment mu({i}, {j}) not kept (orders up to {ORDER})")
        xg, yg = self.xg, self.yg
        return sum(
            comb(i, a) * comb(j, b) * (-xg) ** (i - a) * (-yg) ** (j - b) * self.raw[(a, b)]
            for a in range(i + 1)
            for b in range(j + 1)
        )

    def translated(self, dx: float, dy: float) -> Moments:
        """The moments of the region shifted by (dx, dy)."""
        return Moments(_shift(self.raw, dx, dy))

    m00 = property(lambda self: self.raw[(0, 0)])
    m10 = property(lambda self: self.raw[(1, 0)])
    m01 = property(lambda self: self.raw[(0, 1)])
    m20 = property(lambda self: self.raw[(2, 0)])
    m11 = property(lambda self: self.raw[(1, 1)])
    m02 = property(lambda self: self.raw[(0, 2)])
    xg = property(lambda self: self.raw[(1, 0)] / self.raw[(0, 0)])
    yg = property(lambda self: self.raw[(0, 1)] / self.raw[(0, 0)])
    mu20 = property(lambda self: self.mu(2, 0))
    mu11 = property(lambda self: self.mu(1, 1))
    mu02 = property(lambda self: self.mu(0, 2))


def _shift(raw: dict[tuple[int, int], float], dx: float, dy: float) -> dict:
    """Raw moments of a region translated by (dx, dy): binomial expansion."""
    return {
        (i, j): sum(
            comb(i, a) * comb(j, b) * dx ** (i - a) * dy ** (j - b) * raw[(a, b)]
            for a in range(i + 1)
            for b in range(j + 1)
        )
        for i, j in INDICES
    }
