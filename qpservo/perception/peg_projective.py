"""The bottom face of a polygonal (or, as a fine polygon, round) peg under full
perspective: the image of a regular polygon in the hole opening's plane.

``fit_polygon_projective`` fits the face through ``plane_homography`` composed with a
similarity (centre, scale, rotation: four numbers) so that both side lines touch it and its
lower boundary explains the visible bottom outline; a tracker's warm start refines the last
frame's solution, else a short search over rotations.
"""

from __future__ import annotations

import numpy as np

from qpservo.perception.geometry import (
    Line,
    apply_homography,
    polyline_distance,
    refine_robust,
    unit_polygon,
)
from qpservo.perception.points import CONTOUR_SIGMA_PX

PROJECTIVE_TOUCH_PX = 1.0  # the fitted bottom polygon must touch both side lines this well
PROJECTIVE_SPREAD_PX = 0.75  # ... and explain the bottom outline this well (median)
PROJECTIVE_MAX_POINTS = 40  # outline points used by the fit (evenly subsampled)


def fit_polygon_projective(
    chain: np.ndarray,
    n_sides: int,
    homography: np.ndarray,
    left: Line,
    right: Line,
    axis: Line,
    *,
    hint: np.ndarray | None = None,
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray], np.ndarray] | None:
    """Centre image of a polygonal peg's bottom face under full perspective.

    The face is homography(c + sigma R(psi) unit n-gon) (see ``plane_homography``):
    four numbers, fitted so that both side lines touch the polygon and the polygon's
    boundary between its two touching corners, on the lower side, explains the visible
    bottom outline ``chain`` (N, 2) [px] (robust loss). ``hint``: a previous solution
    to start from; otherwise (or when it fails) six rotations are tried briefly and the
    best one is refined. Returns (centre (2,), (left corner, right corner)) [px] and the
    solution (4,), or None when the fit does not explain the silhouette."""
    if len(chain) > PROJECTIVE_MAX_POINTS:
        chain = chain[np.linspace(0, len(chain) - 1, PROJECTIVE_MAX_POINTS).round().astype(int)]
    face = _BottomFace(chain, n_sides, homography, left, right, axis)
    # warm start: a few damped Gauss-Newton steps from the last frame's solution
    x = refine_robust(face.resid, np.asarray(hint, float)) if hint is not None else None
    if x is None or not face.accept(x):
        x = _search(face, n_sides)
        if x is None:
            return None
    arc, _, _ = face.lower_arc(x)
    return apply_homography(homography, x[None, :2])[0], (arc[0], arc[-1]), x.copy()


class _BottomFace:
    """The model of ``fit_polygon_projective``: a solution x = (c_u, c_v, sigma, psi) in the
    opening's plane frame, its polygon in the image, the lower arc the side lines cut from
    it, and the residuals against the bottom outline ``chain`` (N, 2) [px]. The lower arc
    of each x is computed once (the solvers and the acceptance test ask again for the same
    x; a cached answer is the same numbers)."""

    def __init__(
        self,
        chain: np.ndarray,
        n_sides: int,
        homography: np.ndarray,
        left: Line,
        right: Line,
        axis: Line,
    ) -> None:
        self.chain, self.homography, self.left, self.right = chain, homography, left, right
        self.axis_dir = axis.direction
        self.unit = unit_polygon(n_sides)
        nl = np.array([-left.direction[1], left.direction[0]])
        nr = np.array([-right.direction[1], right.direction[0]])
        self.nl = nl * np.sign((right.point - left.point) @ nl)  # both normals point inwards
        self.nr = nr * np.sign((left.point - right.point) @ nr)
        self._arcs: dict[bytes, tuple[np.ndarray, float, float]] = {}

    def polygon(self, x: np.ndarray) -> np.ndarray:
        """The face's n-gon in the image, (n, 2) [px]."""
        cu, cv, sig, psi = x
        c, s = np.cos(psi), np.sin(psi)
        rot = np.array([[c, s], [-s, c]])
        return apply_homography(self.homography, sig * self.unit @ rot + [cu, cv])

    def lower_arc(self, x: np.ndarray) -> tuple[np.ndarray, float, float]:
        """The polygon's boundary between the vertices touching the side lines, on the
        lower side, left corner first (K, 2) [px], and those vertices' distances inside
        the left and right side lines [px]."""
        key = np.asarray(x, float).tobytes()
        hit = self._arcs.get(key)
        if hit is not None:
            return hit
        q = self.polygon(x)
        dl, dr = (q - self.left.point) @ self.nl, (q - self.right.point) @ self.nr
        il, ir = int(np.argmin(dl)), int(np.argmin(dr))
        n = len(q)
        a1 = q[np.arange(il, il + (ir - il) % n + 1) % n]
        a2 = q[np.arange(ir, ir + (il - ir) % n + 1) % n]
        d = self.axis_dir
        lower = a1 if (a1 @ d).mean() >= (a2 @ d).mean() else a2[::-1]
        out = (lower, dl[il], dr[ir])
        self._arcs[key] = out
        return out

    def resid(self, x: np.ndarray) -> np.ndarray:
        arc, dl, dr = self.lower_arc(x)
        d = polyline_distance(self.chain, arc) / CONTOUR_SIGMA_PX
        return np.concatenate([d, [dl / 0.3, dr / 0.3]])

    def accept(self, x: np.ndarray) -> bool:
        """Both side lines touch the polygon and its lower arc explains the outline."""
        arc, dl, dr = self.lower_arc(x)
        return (
            max(abs(dl), abs(dr)) <= PROJECTIVE_TOUCH_PX
            and np.median(polyline_distance(self.chain, arc)) <= PROJECTIVE_SPREAD_PX
        )

    def fit(self, x0: np.ndarray, nfev: int):
        """scipy's robust least squares from x0 (at most ``nfev`` evaluations), or None."""
        from scipy.optimize import least_squares

        try:
            return least_squares(
                self.resid, x0, loss="soft_l1", f_scale=3.0, max_nfev=nfev, xtol=1e-5, ftol=1e-5
            )
        except ValueError:
            return None


def _search(face: _BottomFace, n_sides: int) -> np.ndarray | None:
    """The full search of ``fit_polygon_projective``: six rotations fitted briefly from the
    outline's centre at the side lines' scale, the best refined; None if not accepted."""
    c0 = apply_homography(np.linalg.inv(face.homography), face.chain.mean(axis=0)[None])[0]
    width = abs((face.right.point - face.left.point) @ face.nl)
    tries = []
    for psi0 in np.linspace(0, 2 * np.pi / n_sides, 6, endpoint=False):
        x0 = np.array([c0[0], c0[1], 1.0, psi0])
        x0[2] = width / max(float(np.ptp(face.polygon(x0) @ face.nl)), 1e-9)  # the sides' gap
        r = face.fit(x0, 12)
        if r is not None:
            tries.append(r)
    if not tries:
        return None
    best = face.fit(min(tries, key=lambda r: r.cost).x, 60)
    if best is None or not face.accept(best.x):
        return None
    return best.x
