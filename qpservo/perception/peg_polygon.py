"""The bottom-face centre of a polygonal peg (square, hexagon) from its silhouette.

With the opening's homography the face is fitted under full perspective
(:func:`fit_polygon_projective`); otherwise an affine model: the bottom corners found by
intersecting the side lines with the bottom edges, the centre of the regular polygon
through them, guarded by a fit regularised by the opening's conic.
"""

from __future__ import annotations

import cv2
import numpy as np

from qpservo.perception.geometry import (
    Line,
    fit_line,
    polyline_distance,
    quarter_turn,
)
from qpservo.perception.peg_outline import chain_between
from qpservo.perception.peg_projective import fit_polygon_projective
from qpservo.perception.points import CONTOUR_SIGMA_PX, SemanticError

__all__ = ["fit_polygon_projective", "polygon_center_affine"]

CORNER_FIT_PX = 0.8  # corner polygon explains the outline this well (mean distance) [px]


CORNER_AGREE_PX = 2.5  # corner-based and plane-fitted polygon centres must agree this well


STRETCH_SIGMA = 0.3  # prior on a polygon's foreshortening relative to the hole's


def polygon_center_affine(
    contour: np.ndarray,
    chain: np.ndarray,
    left: Line,
    right: Line,
    left_low: np.ndarray,
    right_low: np.ndarray,
    axis: Line,
    n_sides: int,
    conic: np.ndarray | None,
    pts: dict[str, np.ndarray],
) -> None:
    """Polygonal peg without the opening's homography (affine image model): the bottom
    corners, then the centre from the corners or a plane-regularised fit; fills
    ``pts`` (peg_bottom_left/right/center)."""
    verts = _bottom_vertices(
        contour, left, right, left_low, right_low, axis, max_vertices=n_sides // 2 + 1
    )
    pts["peg_bottom_left"], pts["peg_bottom_right"] = verts[0], verts[-1]
    inner = (np.abs(left.distance(chain)) > 1.5) & (np.abs(right.distance(chain)) > 1.5)
    by_corners, corner_cost = None, np.inf
    if len(verts) >= 3 and np.count_nonzero(inner) >= 4:
        hull = cv2.convexHull(contour.astype(np.float32)).reshape(-1, 2)
        by_corners, corner_cost = _regular_polygon_center(
            verts, n_sides, chain[inner], hull, return_cost=True
        )
    fitted = None
    if corner_cost >= CORNER_FIT_PX and conic is not None and np.count_nonzero(inner) >= 8:
        fitted = _fit_polygon_with_plane(chain[inner], n_sides, conic, left, right, verts)
    if by_corners is not None and (
        fitted is None
        or corner_cost < CORNER_FIT_PX
        or np.hypot(*(by_corners - fitted)) <= CORNER_AGREE_PX
    ):
        # the corners alone are unbiased; the plane-regularised fit guards them
        pts["peg_bottom_center"] = by_corners
    elif fitted is not None:
        pts["peg_bottom_center"] = fitted
    elif len(verts) == 2 and n_sides == 4 and conic is not None:
        # one edge seen face-on: the centre is half a side behind its midpoint
        off = 0.5 * quarter_turn(conic) @ (verts[1] - verts[0])
        if off[1] > 0:  # behind = up in the image
            off = -off
        pts["peg_bottom_center"] = verts.mean(axis=0) + off
    else:
        hull = cv2.convexHull(contour.astype(np.float32)).reshape(-1, 2)
        pts["peg_bottom_center"] = _regular_polygon_center(verts, n_sides, chain[inner], hull)


def _bottom_vertices(
    contour: np.ndarray,
    left: Line,
    right: Line,
    left_low: np.ndarray,
    right_low: np.ndarray,
    axis: Line,
    *,
    max_vertices: int,
) -> np.ndarray:
    """Vertices of the visible bottom outline of a polygonal peg, left corner to right
    corner; (K, 2).

    The arc between the rough corners is split into straight edges (Douglas-Peucker),
    short edges (split corners, anti-aliasing) and pieces running along a side line
    are dropped, every edge is refitted to its contour points, and the vertices are the
    intersections of consecutive lines in [left side, edges..., right side].
    """
    chain = chain_between(contour, left_low, right_low, axis)
    verts = _best_corners(chain, _bottom_edges(chain), left, right, max_vertices=max_vertices)
    if verts is None:
        raise SemanticError(
            "peg bottom outline does not fit a polygon with its corners on the silhouette "
            "(is the peg occluded?)"
        )
    return verts


def _bottom_edges(chain: np.ndarray) -> list[Line]:
    """The straight edges of the bottom arc (K, 2), left to right: Douglas-Peucker pieces,
    neighbours that are one straight edge merged, short ones dropped, each refitted."""
    approx = cv2.approxPolyDP(chain.astype(np.float32).reshape(-1, 1, 2), 1.5, False)
    approx = approx.reshape(-1, 2).astype(float)
    idx = [int(np.argmin(np.hypot(*(chain - p).T))) for p in approx]
    segs = [chain[i : j + 1] for i, j in zip(idx[:-1], idx[1:], strict=True) if j > i]
    # merge neighbours that are one straight edge (pixel staircases split by Douglas-Peucker)
    merged = True
    while merged and len(segs) > 1:
        merged = False
        for i in range(len(segs) - 1):
            both = np.vstack([segs[i], segs[i + 1]])
            if np.abs(fit_line(both).distance(both)).max() < 1.0:
                segs[i : i + 2] = [both]
                merged = True
                break
    edges = []
    for seg in segs:
        if np.hypot(*(seg[-1] - seg[0])) < 5.0:
            continue
        edges.append(fit_line(seg[1:-1]) if len(seg) >= 6 else fit_line(seg))
    return edges


def _best_corners(
    chain: np.ndarray, edges: list[Line], left: Line, right: Line, *, max_vertices: int
) -> np.ndarray | None:
    """Model selection: which edges (dropping spurious ones at either end, where the
    outline runs into the side lines) give the polyline [left side, edges..., right side]
    whose corners (K, 2) best explain the arc ``chain``; None if no set has corners."""
    best = None
    for k0 in range(min(3, len(edges) + 1)):
        for k1 in range(min(3, len(edges) - k0 + 1)):
            inner = edges[k0 : len(edges) - k1]
            lines = [left, *inner, right]
            corners = []
            for la, lb in zip(lines[:-1], lines[1:], strict=True):
                x = la.intersect(lb)
                if x is None:
                    break
                corners.append(x)
            if len(corners) != len(lines) - 1:
                continue
            verts = np.array(corners)
            if len(verts) > max_vertices:
                continue
            off = max(np.hypot(*(chain - v).T).min() for v in verts)
            # a corner off the silhouette means a wrong edge set
            cost = polyline_distance(chain, verts).mean() + 0.1 * len(verts) + max(0, off - 2)
            if best is None or cost < best[0]:
                best = (cost, verts)
    return None if best is None else best[1]


def _fit_polygon_with_plane(
    chain: np.ndarray,
    n_sides: int,
    plane: np.ndarray,
    left: Line,
    right: Line,
    verts: np.ndarray,
) -> np.ndarray | None:
    """Centre of the peg's bottom n-gon fitted to its visible outline.

    The polygon is the unit n-gon mapped by sigma * Q^-1/2 R(psi) + c: the foreshortening
    Q of a horizontal plane comes from the hole's opening (``plane_conic``), so only
    scale, rotation and centre (4 numbers) are fitted: to the bottom outline points
    (robust loss) and to the two side lines, which must touch the polygon. Returns None
    when the fit does not explain the outline (then the corner method is used)."""
    from scipy.optimize import least_squares

    polygon, resid = _plane_polygon_model(chain, n_sides, plane, left, right)
    nl = np.array([-left.direction[1], left.direction[0]])
    w = 0.5 * abs((right.point - left.point) @ nl)
    # scale: the opening's ellipse has support half-width sqrt(n^T Q^-1 n) for sig = 1
    sig0 = w / max(np.sqrt(nl @ np.linalg.inv(plane) @ nl), 1e-9)
    c0 = 0.5 * (verts[0] + verts[-1])
    best = None
    for psi0 in np.linspace(0, 2 * np.pi / n_sides, 8, endpoint=False):
        x0 = np.array([sig0, psi0, c0[0], c0[1] - 0.3 * w, 0.0, 0.0])
        try:
            r = least_squares(resid, x0, loss="soft_l1", f_scale=3.0, max_nfev=200)
        except ValueError:
            continue
        if best is None or r.cost < best.cost:
            best = r
    if best is None:
        return None
    d = polyline_distance(chain, np.vstack([polygon(best.x), polygon(best.x)[:1]]))
    if np.median(d) > 1.0 or np.mean(d < 1.5) < 0.8:
        return None
    return best.x[2:4].copy()


def _plane_polygon_model(chain: np.ndarray, n_sides: int, plane: np.ndarray, left, right):
    """``_fit_polygon_with_plane``'s model of x = (sigma, psi, c_u, c_v, eps, gamma):
    (polygon(x) -> (n, 2) [px], resid(x) -> the residuals against ``chain`` (N, 2) and
    the side lines, with priors on the stretch eps and the skew gamma)."""
    evals, evecs = np.linalg.eigh(np.linalg.inv(plane))
    a0 = evecs @ np.diag(np.sqrt(evals)) @ evecs.T  # A A^T = Q^-1 (unit circle -> opening)
    ang = 2 * np.pi * np.arange(n_sides) / n_sides
    unit = np.column_stack([np.cos(ang), np.sin(ang)])  # circumradius 1
    nl = np.array([-left.direction[1], left.direction[0]])
    nr = np.array([-right.direction[1], right.direction[0]])
    ax = left.direction + right.direction
    ax = ax / np.linalg.norm(ax)
    nx = np.array([-ax[1], ax[0]])

    def polygon(x: np.ndarray) -> np.ndarray:
        sig, psi, cu, cv, eps, gam = x
        r = np.array([[np.cos(psi), -np.sin(psi)], [np.sin(psi), np.cos(psi)]])
        # foreshortening (stretch along the axis) and skew differ from the hole's
        stretch = np.eye(2) + eps * np.outer(ax, ax) + gam * np.outer(nx, ax)
        return (sig * (stretch @ a0 @ r @ unit.T)).T + [cu, cv]

    def resid(x: np.ndarray) -> np.ndarray:
        q = polygon(x)
        d = polyline_distance(chain, np.vstack([q, q[:1]]))
        # the side lines are support lines of the polygon: extreme vertex on each line
        dl = (q - left.point) @ nl
        dr = (q - right.point) @ nr
        sl = dl.max() if (dl.max() > -dl.min()) else dl.min()
        sr = dr.max() if (dr.max() > -dr.min()) else dr.min()
        return np.concatenate(
            [d / CONTOUR_SIGMA_PX, [sl / 0.5, sr / 0.5, x[4] / STRETCH_SIGMA, x[5] / STRETCH_SIGMA]]
        )

    return polygon, resid


def _regular_polygon_center(
    verts: np.ndarray,
    n_sides: int,
    chain: np.ndarray | None = None,
    hull: np.ndarray | None = None,
    *,
    return_cost: bool = False,
):
    """Centre of a regular n-gon from the images of visible bottom vertices (K, 2).

    The vertices are consecutive corners of the polygon except that a corner may hide
    in a nearly straight join (an edge seen end-on), so every increasing assignment of
    polygon indices is tried: each gives an affine image of the unit n-gon (exact for
    3 vertices, least squares for more), scored by how well its boundary explains the
    visible bottom outline ``chain`` and whether its hidden corners stay inside the
    silhouette ``hull``. With two vertices the midpoint is returned.
    """

    k = len(verts)
    if k > n_sides // 2 + 2:
        raise SemanticError(
            f"peg bottom outline has {k} corners; a {n_sides}-gon shows at most "
            f"{n_sides // 2 + 2} (is the peg occluded?)"
        )
    if k < 3:
        return verts.mean(axis=0)
    ang_all = 2 * np.pi * np.arange(n_sides) / n_sides
    model_all = np.column_stack([np.cos(ang_all), np.sin(ang_all), np.ones(n_sides)])
    best = None
    for idx in [tuple(range(k))]:
        coef, *_ = np.linalg.lstsq(model_all[list(idx)], verts, rcond=None)
        if chain is None:
            return coef[2]
        q = model_all @ coef
        cost = polyline_distance(chain, np.vstack([q, q[:1]])).mean()
        cost += 0.2 * np.linalg.norm(model_all[list(idx)] @ coef - verts, axis=1).mean()
        if hull is not None:
            h32 = hull.astype(np.float32).reshape(-1, 1, 2)
            out = [-cv2.pointPolygonTest(h32, (float(x), float(y)), True) for x, y in q]
            cost += sum(max(0.0, o - 1.0) for o in out)
        if best is None or cost < best[0]:
            best = (cost, coef[2])
    assert best is not None  # the one assignment is always scored
    if return_cost:
        return best[1], best[0]
    return best[1]
