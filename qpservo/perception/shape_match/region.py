"""The matched region O (the paper's fig. 7) as polygons, and its exact moments.

Moments of a polygon follow from Green's theorem edge by edge (closed form, exact for the
polygon), so the region between the matched outer contour and its hole has exact moments
without rasterising it. Orientation: outer boundaries have positive signed area, holes
negative, in (x right, y down) pixel coordinates; the region's moments are their sum.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb

import numpy as np


def polygon_moments(poly: np.ndarray, max_order: int = 2) -> dict[tuple[int, int], float]:
    """Raw moments m_pq = integral of x^p y^q over a simple polygon (K, 2), p + q <= max_order.

    Signed: a polygon traversed with negative shoelace area gives negated moments.
    """
    p_ = np.asarray(poly, float)
    if p_.ndim != 2 or p_.shape[1] != 2 or len(p_) < 3:
        raise ValueError(f"polygon_moments: need a (K >= 3, 2) polygon, got {p_.shape}")
    x0, y0 = p_[:, 0], p_[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    cross = x0 * y1 - x1 * y0
    out = {}
    for p in range(max_order + 1):
        for q in range(max_order + 1 - p):
            acc = np.zeros_like(x0)
            for i in range(p + 1):
                for j in range(q + 1):
                    c = comb(i + j, i) * comb(p + q - i - j, q - j)
                    acc += c * x0**i * x1 ** (p - i) * y0**j * y1 ** (q - j)
            norm = (p + q + 2) * (p + q + 1) * comb(p + q, p)
            out[(p, q)] = float(np.sum(cross * acc) / norm)
    return out


def signed_area(poly: np.ndarray) -> float:
    """Shoelace area of a polygon (K, 2) [px^2]; positive for the orientation we use."""
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def orient(poly: np.ndarray, *, hole: bool) -> np.ndarray:
    """The polygon traversed so that its signed area is positive (outer) or negative (hole)."""
    a = signed_area(poly)
    return poly[::-1].copy() if (a < 0) != hole else poly


@dataclass(frozen=True)
class Region:
    """Outer boundaries and holes, each (K, 2) [px], oriented as described above."""

    outer: tuple[np.ndarray, ...]
    holes: tuple[np.ndarray, ...]

    def moments(self, max_order: int = 2) -> dict[tuple[int, int], float]:
        """Exact raw moments {(p, q): m_pq} of the region (holes subtracted)."""
        total: dict[tuple[int, int], float] = {}
        for poly in (*self.outer, *self.holes):
            for k, v in polygon_moments(poly, max_order).items():
                total[k] = total.get(k, 0.0) + v
        return total

    @property
    def area(self) -> float:
        """m00 [px^2]."""
        return sum(signed_area(p) for p in (*self.outer, *self.holes))

    @property
    def centroid(self) -> np.ndarray:
        """(x_g, y_g) = (m10, m01) / m00 [px], (2,)."""
        m = self.moments(1)
        return np.array([m[(1, 0)], m[(0, 1)]]) / m[(0, 0)]


def central_moments(m: dict[tuple[int, int], float]) -> dict[tuple[int, int], float]:
    """Second-order central moments mu20, mu11, mu02 from raw moments up to order 2."""
    xg, yg = m[(1, 0)] / m[(0, 0)], m[(0, 1)] / m[(0, 0)]
    return {
        (2, 0): m[(2, 0)] - xg * m[(1, 0)],
        (1, 1): m[(1, 1)] - xg * m[(0, 1)],
        (0, 2): m[(0, 2)] - yg * m[(0, 1)],
    }
