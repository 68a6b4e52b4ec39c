"""The peg's semantic points from its outer contour.

In an affine (weak-perspective) image the side lines touch the bottom outline at two
antipodal points of the (centrally symmetric) bottom face, so the face centre is the
midpoint of the two bottom silhouette corners. For a square or hexagonal peg those corners
are sharp (:mod:`qpservo.perception.peg_polygon`); for a cylinder they are tangent points
(ill-defined along the line), so the bottom arc is fitted instead: in the frame (t across,
s along the axis) the bottom ellipse is ``s = s_c + b sqrt(1 - (t / w)^2)``, linear in
(s_c, b).
"""

from __future__ import annotations

import cv2
import numpy as np

from qpservo.perception.geometry import Line, pole_center
from qpservo.perception.hole import HolePlane
from qpservo.perception.peg_outline import (
    PegGeometry,
    axis_of,
    bottom_chain,
    chain_between,
    side_lines,
)
from qpservo.perception.peg_polygon import polygon_center_affine
from qpservo.perception.peg_projective import fit_polygon_projective
from qpservo.perception.points import CONTOUR_SIGMA_PX, SemanticError

PRIOR_REL_SIGMA = 0.02  # bottom-face vs opening foreshortening mismatch (relative)
CIRCLE_SIDES = 48  # a circle as a regular polygon in the projective fit (0.2 % off round)


#: a peg point farther outside the convex hull of the peg's silhouette than this fraction
#: of the silhouette's width (and at least ``HULL_MIN_PX``) is a failed fit (``check_inside``)
HULL_FRACTION = 0.1
HULL_MIN_PX = 3.0


def check_inside(point: np.ndarray, outer: np.ndarray) -> None:
    """Raise SemanticError when the fitted peg point (2,) lies outside the convex hull of
    the peg's silhouette outline ``outer`` (N, 2) by more than the tolerance
    (``HULL_FRACTION``): the bottom face's centre is a point of the convex peg, so its
    image lies inside the image of the peg, which is the silhouette's hull (a fit that
    extrapolates the centre far off the silhouette picked the wrong corners or plane)."""
    hull = cv2.convexHull(np.asarray(outer, np.float32).reshape(-1, 1, 2))
    inside = cv2.pointPolygonTest(hull, (float(point[0]), float(point[1])), True)
    tol = max(HULL_FRACTION * float(np.ptp(outer[:, 0])), HULL_MIN_PX)
    if inside < -tol:
        raise SemanticError(
            f"the fitted peg point ({point[0]:.1f}, {point[1]:.1f}) px lies {-inside:.1f} px "
            f"outside the peg's silhouette (tolerance {tol:.1f} px): the bottom-outline fit "
            "failed on this frame"
        )


def peg_geometry(
    contour: np.ndarray,
    shape: str,
    *,
    plane: HolePlane | None = None,
    image_size: tuple[int, int] | None = None,
    face_hint: np.ndarray | None = None,
    learned_mask: bool = False,
) -> PegGeometry:
    """Semantic points of a peg from its outer contour (N, 2) [px] and its shape name.

    plane: optional ``hole_plane`` of this view. With a polygonal opening's homography a
    polygonal peg's bottom face is fitted under full perspective (``fit_polygon_projective``);
    otherwise the opening's ellipse regularises a cylinder's bottom-ellipse height (the
    arc alone fixes it poorly) and a polygon's affine fit, and a square peg showing a
    single bottom edge (seen face-on) gets its centre half a side behind that edge.
    face_hint: the ``face`` of the previous frame's PegGeometry, to start the projective
    fit from (a tracker's warm start; the fit falls back to a full search).
    learned_mask: the contour is a learned segmenter's (its side lines bridge the mask's
    stray bumps, ``peg_outline.side_lines(bridge_dents=True)``).
    """
    conic = plane.conic if plane is not None else None
    if len(contour) < 20:
        raise SemanticError(f"peg contour too small ({len(contour)} points)")
    (left, left_low), (right, right_low) = side_lines(
        contour, image_size=image_size, bridge_dents=learned_mask
    )
    v0, v1 = contour[:, 1].min(), contour[:, 1].max()
    axis = axis_of(left, right, (v0, v1))
    n_axis = np.array([-axis.direction[1], axis.direction[0]])
    chain, s, t, _ = bottom_chain(contour, axis, left, right, margin=1.0)
    if len(chain) < 6:
        raise SemanticError("peg silhouette has no visible bottom edge")
    if shape == "cylinder":
        pts = _cylinder_points(contour, chain, s, left, right, axis, n_axis, conic)
        face = None
        if plane is not None and plane.homography is not None:
            fit = _circle_projective(contour, pts, left, right, axis, plane, face_hint)
            if fit is not None:
                pts["peg_bottom_center"], face = fit
        if face is None and plane is not None and plane.horizon is not None:
            pts["peg_bottom_center"] = _perspective_center(pts, axis, plane.horizon)
    else:
        sides = ((left, left_low), (right, right_low))
        pts, face = _polygon_points(contour, shape, chain, s, t, sides, axis, plane, face_hint)
    check_inside(pts["peg_bottom_center"], contour)
    s_all = (contour - axis.point) @ axis.direction
    pts["peg_axis_top"] = axis.point + s_all.min() * axis.direction
    return PegGeometry(left=left, right=right, axis=axis, points=pts, face=face)


def peg_points(
    contour: np.ndarray,
    shape: str,
    *,
    plane: HolePlane | None = None,
    image_size: tuple[int, int] | None = None,
    learned_mask: bool = False,
) -> dict[str, np.ndarray]:
    """Named semantic points of a peg (see DESCRIPTIONS), each (2,) [px].

    image_size (width, height) [px] sharpens the test that the side lines are images of
    vertical edges (meeting below the image, near its vertical centre line)."""
    geo = peg_geometry(
        contour, shape, plane=plane, image_size=image_size, learned_mask=learned_mask
    )
    return geo.points


def _cylinder_points(contour, chain, s, left: Line, right: Line, axis: Line, n_axis, conic):
    """A cylinder's bottom corners, centre and lowest point from its bottom arc."""
    pts: dict[str, np.ndarray] = {}

    # bottom arc: s = s_c + b * sqrt(1 - (t/w)^2), least squares in (s_c, b), with t
    # and w measured across the (converging) side lines at each point's level
    def across(p: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        row = Line(p, n_axis)
        pl, pr = left.intersect(row), right.intersect(row)
        return None if pl is None or pr is None else (pl, pr)

    ts, ss, ws = _arc_across(chain, s, left, right, n_axis)
    if len(ts) < 6:
        raise SemanticError("peg bottom edge too short to fit")
    w = float(np.median(ws))
    # the arc rises at most one half-width above its lowest point (b <= w): drop the rest
    keep = ss > ss.max() - 1.1 * w
    ts, ss = ts[keep], ss[keep]
    prior = None
    if conic is not None:
        # same foreshortening as the hole's opening: b / w = (a^T Q a)^-1/2 / (n^T Q^-1 n)^1/2
        w_h = np.sqrt(n_axis @ np.linalg.inv(conic) @ n_axis)
        b_h = 1.0 / np.sqrt(axis.direction @ conic @ axis.direction)
        prior = (b_h / w_h) * w
    # the contour's noise is per pixel of outline: denser points (a finer render's
    # contour) each weigh less, so the prior on b weighs the same at any density
    spacing = float(np.median(np.hypot(*np.diff(contour, axis=0).T)))
    sigma_pt = CONTOUR_SIGMA_PX / np.sqrt(np.clip(spacing, 0.1, 1.0))
    for _ in range(3):  # least squares with outlier rejection (and the prior on b)
        a = np.column_stack([np.ones(len(ts)), np.sqrt(np.clip(1 - ts**2, 0, 1))])
        a_w, y_w = a / sigma_pt, ss / sigma_pt
        if prior is not None:
            sig = PRIOR_REL_SIGMA * prior + 0.2
            a_w = np.vstack([a_w, [0.0, 1.0 / sig]])
            y_w = np.append(y_w, prior / sig)
        (s_c, b), *_ = np.linalg.lstsq(a_w, y_w, rcond=None)
        res = np.abs(a @ np.array([s_c, b]) - ss)
        good = res < max(1.0, 3 * np.median(res))
        if good.all() or good.sum() < 6:
            break
        ts, ss = ts[good], ss[good]
    lr = across(axis.point + s_c * axis.direction)
    if lr is None:
        raise SemanticError("peg side lines are parallel to the axis normal")
    pts["peg_bottom_left"], pts["peg_bottom_right"] = lr
    center = 0.5 * (lr[0] + lr[1])
    pts["peg_bottom_center"] = center
    pts["peg_lowest"] = center + b * axis.direction
    return pts


def _arc_across(
    chain: np.ndarray, s: np.ndarray, left: Line, right: Line, n_axis: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bottom arc's points (K, 2) in the frame across the side lines: for each point p,
    the side lines' points pl, pr on the line through p along ``n_axis``, the local
    half-width w = |pr - pl| / 2 and p's offset t from their midpoint towards pr; the
    points with |t| < 0.92 w -> (t / w, s, w), each (M,). (All points at once, each
    computed as ``Line.intersect`` and a 2-vector dot product do it one at a time.)"""
    pl, pr = _intersect_all(left, chain, n_axis), _intersect_all(right, chain, n_axis)
    if pl is None or pr is None:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    w_loc = 0.5 * np.hypot(pr[:, 0] - pl[:, 0], pr[:, 1] - pl[:, 1])
    tt = np.vecdot(chain - 0.5 * (pl + pr), (pr - pl) / (2 * w_loc)[:, None])
    keep = np.abs(tt) < 0.92 * w_loc
    return tt[keep] / w_loc[keep], s[keep], w_loc[keep]


def _intersect_all(line: Line, pts: np.ndarray, direction: np.ndarray) -> np.ndarray | None:
    """``line.intersect(Line(p, direction))`` for every point p of pts (N, 2) -> (N, 2),
    or None where the lines are parallel (then for every p)."""
    a = np.column_stack([line.direction, -direction])
    if abs(np.linalg.det(a)) < 1e-6:
        return None
    st = np.linalg.solve(np.broadcast_to(a, (len(pts), 2, 2)), (pts - line.point)[..., None])
    return line.point + st[:, 0] * line.direction


def _circle_projective(contour, pts: dict, left: Line, right: Line, axis: Line, plane, hint):
    """The bottom face as the image of a circle in the hole's plane (``plane.homography``
    composed with a similarity, exact under perspective: ``fit_polygon_projective`` with a
    fine regular polygon), fitted to the bottom arc between the side lines and touching
    both: (centre (2,) [px], solution (4,)) or None when the fit does not explain the arc."""
    arc = chain_between(contour, pts["peg_bottom_left"], pts["peg_bottom_right"], axis)
    bottom = arc[(np.abs(left.distance(arc)) > 1.0) & (np.abs(right.distance(arc)) > 1.0)]
    if len(bottom) < 8:
        return None
    fit = fit_polygon_projective(
        bottom, CIRCLE_SIDES, plane.homography, left, right, axis, hint=hint
    )
    return None if fit is None else (fit[0], fit[2])


def _perspective_center(pts: dict, axis: Line, horizon: np.ndarray) -> np.ndarray:
    """The bottom face's centre image as the pole of the horizon (``pole_center``) with
    respect to the fitted bottom ellipse: conjugate semi-diameters half the chord between
    the side lines' tangent points and (lowest point - centre) along the axis."""
    c = pts["peg_bottom_center"]
    half = 0.5 * (pts["peg_bottom_right"] - pts["peg_bottom_left"])
    down = pts["peg_lowest"] - c
    q_inv = np.outer(half, half) + np.outer(down, down)
    return pole_center(c, np.linalg.inv(q_inv), horizon)


def _polygon_points(contour, shape: str, chain, s, t, sides, axis: Line, plane, face_hint):
    """A polygonal peg's bottom corners, centre (projective fit, else affine) and lowest
    point; also the projective solution (or None)."""
    (left, left_low), (right, right_low) = sides
    conic = plane.conic if plane is not None else None
    pts: dict[str, np.ndarray] = {}
    face = None
    n_sides = {"square": 4, "hexagon": 6}.get(shape)
    if n_sides is None:
        raise SemanticError(f"unknown peg shape {shape!r} (cylinder, square, hexagon)")
    arc = chain_between(contour, left_low, right_low, axis)
    fit = None
    if plane is not None and plane.homography is not None:
        bottom = arc[(np.abs(left.distance(arc)) > 1.0) & (np.abs(right.distance(arc)) > 1.0)]
        if len(bottom) >= 8:
            fit = fit_polygon_projective(
                bottom, n_sides, plane.homography, left, right, axis, hint=face_hint
            )
    if fit is not None:
        pts["peg_bottom_center"], corners, face = fit
        pts["peg_bottom_left"], pts["peg_bottom_right"] = corners
    else:
        polygon_center_affine(
            contour, arc, left, right, left_low, right_low, axis, n_sides, conic, pts
        )
    ks = int(np.argmax(s))
    on_axis = np.abs(t) < 2.0
    if on_axis.any():
        j = np.argmax(np.where(on_axis, s, -np.inf))
        pts["peg_lowest"] = axis.point + s[j] * axis.direction
    else:
        pts["peg_lowest"] = chain[ks]
    return pts, face
