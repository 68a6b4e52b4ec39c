"""Semantic points measured from object masks (sub-pixel, no tracking state).

The controller aligns one 3D point of the peg with one 3D point of the hole in
both views; when their images coincide in both views the 3D points coincide. The
two points are

* ``peg_bottom_center``: the centre of the peg's bottom face (on its axis);
* ``hole_top_center``: the centre of the hole's top opening (on the fixture's top plane),

and this module measures their images from the masks alone:

* Peg: the silhouette of a vertical prism or cylinder is bounded by two straight
  side lines and, at the bottom, by the near half of the bottom face's outline.
  In an affine (weak-perspective) image the side lines touch the bottom outline
  at two antipodal points of the (centrally symmetric) bottom face, so the face
  centre is the midpoint of the two bottom silhouette corners. For a square or
  hexagonal peg those corners are sharp and found as the bottom ends of the side
  lines, refined by intersecting each side line with the adjacent bottom edge.
  For a cylinder the corners are tangent points (ill-defined along the line), so
  the bottom arc is fitted instead: in the frame (t across, s along the axis) the
  bottom ellipse is ``s = s_c + b sqrt(1 - (t / w)^2)``, linear in (s_c, b).
* Hole: the fixture's top face is red and the hole's walls and bottom are not, so
  the red mask has an inner contour, the opening's top rim. Its area centroid is
  the opening centre (affine images keep centroids); rim points next to the peg
  are treated as occluded, and a partly occluded round rim is fitted with an
  ellipse on the visible arc. A polygonal rim that is occluded gives no value.

Perspective makes both rules approximate (a fraction of a pixel at the working
distances of the tasks; ``benchmarks/perception_bench.py`` measures it).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from qpservo.errors import QPServoError

PEG_POINT = "peg_bottom_center"
CONTOUR_SIGMA_PX = 0.35  # noise of a binary mask's contour [px]
CORNER_FIT_PX = 0.8  # corner polygon explains the outline this well (mean distance) [px]
CORNER_AGREE_PX = 2.5  # corner-based and plane-fitted polygon centres must agree this well
STRETCH_SIGMA = 0.3  # prior on a polygon's foreshortening relative to the hole's
PRIOR_REL_SIGMA = 0.02  # bottom-face vs opening foreshortening mismatch (relative)
HOLE_POINT = "hole_top_center"

DESCRIPTIONS = {
    "peg_bottom_center": "centre of the peg's bottom face, on the peg's axis",
    "peg_bottom_left": "left bottom corner of the peg's silhouette (side meets bottom edge)",
    "peg_bottom_right": "right bottom corner of the peg's silhouette (side meets bottom edge)",
    "peg_lowest": "lowest point of the peg's bottom edge, on the axis",
    "peg_axis_top": "top of the visible part of the peg's axis",
    "hole_top_center": "centre of the hole's top opening, on the fixture's top plane",
    "hole_far_rim": "far rim of the hole (topmost point of the opening in the image)",
    "hole_near_rim": "near rim of the hole (lowest point of the opening in the image)",
    "hole_left_rim": "left rim of the hole (leftmost point of the opening)",
    "hole_right_rim": "right rim of the hole (rightmost point of the opening)",
}


class SemanticError(QPServoError, ValueError):
    """A semantic point cannot be measured from this mask (what and why)."""


@dataclass(frozen=True)
class Line:
    """A 2D line through ``point`` with unit ``direction`` (both shape (2,))."""

    point: np.ndarray
    direction: np.ndarray

    def distance(self, pts: np.ndarray) -> np.ndarray:
        """Signed distance of (N, 2) points from the line, shape (N,)."""
        n = np.array([-self.direction[1], self.direction[0]])
        return (pts - self.point) @ n

    def intersect(self, other: Line) -> np.ndarray | None:
        a = np.column_stack([self.direction, -other.direction])
        if abs(np.linalg.det(a)) < 1e-6:
            return None
        st = np.linalg.solve(a, other.point - self.point)
        return self.point + st[0] * self.direction


def _fit_line(pts: np.ndarray) -> Line:
    vx, vy, x0, y0 = cv2.fitLine(pts.astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).ravel()
    d = np.array([vx, vy], float)
    if d[1] < 0:  # orient downwards (+v)
        d = -d
    return Line(np.array([x0, y0], float), d / np.linalg.norm(d))


def _side_lines(
    contour: np.ndarray,
    *,
    image_size: tuple[int, int] | None = None,
    max_tilt_deg: float = 40.0,
    min_len_frac: float = 0.15,
    max_roll_deg: float = 8.0,
) -> tuple[tuple[Line, np.ndarray], tuple[Line, np.ndarray]]:
    """The two straight silhouette sides of a peg contour (N, 2): ((left, corner), (right,
    corner)) with a rough bottom corner a few px up each side.

    The sides are images of vertical edges, so (camera looking down, no roll) they
    converge downwards to a vanishing point below the image, or are parallel. Among
    the long near-vertical hull edges left and right of the silhouette, the pair that
    satisfies this and sits lowest is taken: edges higher up may be occlusion
    boundaries (the gripper's fingers); steep edges of the bottom outline fail the
    vanishing-point test. With ``image_size`` (width, height) the vanishing point must
    also lie below the image centre within ``max_roll_deg`` (upright cameras).
    """
    hull = cv2.convexHull(contour.astype(np.float32)).reshape(-1, 2).astype(float)
    poly = cv2.approxPolyDP(hull.astype(np.float32).reshape(-1, 1, 2), 1.0, True)
    poly = poly.reshape(-1, 2).astype(float)
    n = len(poly)
    v_top, v_bot = contour[:, 1].min(), contour[:, 1].max()
    height = v_bot - v_top
    cu = contour[:, 0].mean()
    v_lim = float(image_size[1]) if image_size else v_bot + 2 * height
    cand: dict[str, list[tuple[np.ndarray, np.ndarray, Line]]] = {"left": [], "right": []}
    for i in range(n):
        p, q = poly[i], poly[(i + 1) % n]
        d = q - p
        length = np.hypot(*d)
        tilt = np.degrees(np.arctan2(abs(d[0]), abs(d[1])))
        if tilt > max_tilt_deg or length < min_len_frac * height:
            continue
        side = "left" if (p[0] + q[0]) / 2 < cu else "right"
        cand[side].append((p, q, _fit_line(np.array([p, q]))))
    best = None
    for pl, ql, ll in cand["left"]:
        for pr, qr, lr in cand["right"]:
            cross = ll.direction[0] * lr.direction[1] - ll.direction[1] * lr.direction[0]
            x = ll.intersect(lr) if abs(cross) > np.sin(np.radians(3.0)) else None
            if x is not None and x[1] < v_lim:
                continue  # they meet above the image bottom: not two vertical edges
            if x is not None and image_size is not None:
                # an upright camera (no roll) sees the vertical vanishing point at u = cx
                cx, cy = (image_size[0] - 1) / 2, (image_size[1] - 1) / 2
                if abs(x[0] - cx) > np.tan(np.radians(max_roll_deg)) * (x[1] - cy):
                    continue
            low = max(pl[1], ql[1]) + max(pr[1], qr[1])
            length = min(np.hypot(*(ql - pl)), np.hypot(*(qr - pr)))
            score = low + 0.1 * length
            if best is None or score > best[0]:
                best = (score, (pl, ql), (pr, qr))
    if best is None:
        raise SemanticError(
            "peg silhouette has no two straight sides converging downwards (is the peg "
            "upright and unoccluded?)"
        )
    found = [best[1], best[2]]
    found.sort(key=lambda pq: pq[0][0] + pq[1][0])  # left first
    lines = []
    for p, q in found:
        rough = _fit_line(np.array([p, q]))
        s = (contour - rough.point) @ rough.direction
        sp, sq = sorted(((p - rough.point) @ rough.direction, (q - rough.point) @ rough.direction))
        sel = (np.abs(rough.distance(contour)) < 1.5) & (s > sp + 2) & (s < sq - 2)
        pts = contour[sel] if np.count_nonzero(sel) >= 4 else np.array([p, q])
        line = _grow_from_bottom(pts, rough) if len(pts) >= 16 else _fit_line(pts)
        # rough bottom corner: a little above the edge's lower end, so the bottom arc starts
        # on the side line and the corner is found by intersection
        low_end = p if p[1] > q[1] else q
        s_low = (low_end - line.point) @ line.direction
        lines.append((line, line.point + (s_low - 6.0) * line.direction))
    return lines[0], lines[1]


def _grow_from_bottom(pts: np.ndarray, rough: Line, *, tol: float = 0.6) -> Line:
    """Line through a side's contour points (N, 2), grown upwards from its lowest part:
    the top of a side may be an occluding finger's edge a pixel or two off the side's
    line, and the lower end, next to the bottom face, matters most."""
    order = np.argsort(-((pts - rough.point) @ rough.direction))  # lowest first
    pts = pts[order]
    n0 = max(8, len(pts) // 3)
    line = _fit_line(pts[:n0])
    d = np.abs(line.distance(pts))
    bad = np.nonzero(d[n0:] > tol)[0]
    # stop at the first of three consecutive points off the line
    runs = [b for b in bad if {b, b + 1, b + 2} <= set(bad)]
    end = n0 + (runs[0] if runs else len(pts) - n0)
    return _fit_line(pts[:end])


@dataclass(frozen=True)
class PegGeometry:
    """Intermediate geometry of a peg silhouette (all in pixels)."""

    left: Line
    right: Line
    axis: Line
    points: dict[str, np.ndarray]
    face: np.ndarray | None = None  # projective bottom-face fit (c_x, c_y, sigma, psi), if any


def _axis_of(left: Line, right: Line, v_levels: tuple[float, float]) -> Line:
    """Midline of the two side lines: through their midpoints at two image rows."""
    mids = []
    for v in v_levels:
        row = Line(np.array([0.0, v]), np.array([1.0, 0.0]))
        pl, pr = left.intersect(row), right.intersect(row)
        if pl is None or pr is None:
            raise SemanticError("peg side lines are horizontal")
        mids.append(0.5 * (pl + pr))
    d = mids[1] - mids[0]
    return Line(mids[0], d / np.linalg.norm(d))


def _bottom_chain(contour: np.ndarray, axis: Line, left: Line, right: Line, margin: float):
    """Contour points below the silhouette's mid-height and strictly between the sides."""
    s = (contour - axis.point) @ axis.direction
    # inside between the side lines, with a margin
    inside_l = np.abs(left.distance(contour)) > margin
    inside_r = np.abs(right.distance(contour)) > margin
    t = axis.distance(contour)
    w_l, w_r = (
        np.abs(axis.distance(left.point[None])[0]),
        np.abs(axis.distance(right.point[None])[0]),
    )
    w = 0.5 * (w_l + w_r)
    between = np.abs(t) < w - margin
    low = s > np.median(s)
    sel = inside_l & inside_r & between & low
    return contour[sel], s[sel], t[sel], w


def peg_geometry(
    contour: np.ndarray,
    shape: str,
    *,
    plane: HolePlane | None = None,
    image_size: tuple[int, int] | None = None,
    face_hint: np.ndarray | None = None,
) -> PegGeometry:
    """Semantic points of a peg from its outer contour (N, 2) [px] and its shape name.

    plane: optional ``hole_plane`` of this view. With a polygonal opening's homography a
    polygonal peg's bottom face is fitted under full perspective (``_fit_polygon_projective``);
    otherwise the opening's ellipse regularises a cylinder's bottom-ellipse height (the
    arc alone fixes it poorly) and a polygon's affine fit, and a square peg showing a
    single bottom edge (seen face-on) gets its centre half a side behind that edge.
    face_hint: the ``face`` of the previous frame's PegGeometry, to start the projective
    fit from (a tracker's warm start; the fit falls back to a full search).
    """
    conic = plane.conic if plane is not None else None
    if len(contour) < 20:
        raise SemanticError(f"peg contour too small ({len(contour)} points)")
    (left, left_low), (right, right_low) = _side_lines(contour, image_size=image_size)
    v0, v1 = contour[:, 1].min(), contour[:, 1].max()
    axis = _axis_of(left, right, (v0, v1))
    n_axis = np.array([-axis.direction[1], axis.direction[0]])
    chain, s, t, w = _bottom_chain(contour, axis, left, right, margin=1.0)
    if len(chain) < 6:
        raise SemanticError("peg silhouette has no visible bottom edge")
    pts: dict[str, np.ndarray] = {}
    face = None
    if shape == "cylinder":
        # bottom arc: s = s_c + b * sqrt(1 - (t/w)^2), least squares in (s_c, b), with t
        # and w measured across the (converging) side lines at each point's level
        def across(p: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
            row = Line(p, n_axis)
            pl, pr = left.intersect(row), right.intersect(row)
            return None if pl is None or pr is None else (pl, pr)

        ts, ss, ws = [], [], []
        for p, sp in zip(chain, s, strict=True):
            lr = across(p)
            if lr is None:
                continue
            pl, pr = lr
            w_loc = 0.5 * np.hypot(*(pr - pl))
            tt = (p - 0.5 * (pl + pr)) @ ((pr - pl) / (2 * w_loc))
            if abs(tt) < 0.92 * w_loc:
                ts.append(tt / w_loc)
                ss.append(sp)
                ws.append(w_loc)
        if len(ts) < 6:
            raise SemanticError("peg bottom edge too short to fit")
        ts, ss = np.array(ts), np.array(ss)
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
    else:
        n_sides = {"square": 4, "hexagon": 6}.get(shape)
        if n_sides is None:
            raise SemanticError(f"unknown peg shape {shape!r} (cylinder, square, hexagon)")
        arc = _chain_between(contour, left_low, right_low, axis)
        fit = None
        if plane is not None and plane.homography is not None:
            bottom = arc[(np.abs(left.distance(arc)) > 1.0) & (np.abs(right.distance(arc)) > 1.0)]
            if len(bottom) >= 8:
                fit = _fit_polygon_projective(
                    bottom, n_sides, plane.homography, left, right, axis, hint=face_hint
                )
        if fit is not None:
            pts["peg_bottom_center"], corners, face = fit
            pts["peg_bottom_left"], pts["peg_bottom_right"] = corners
        else:
            _polygon_center_affine(
                contour, arc, left, right, left_low, right_low, axis, n_sides, conic, pts
            )
        ks = int(np.argmax(s))
        on_axis = np.abs(t) < 2.0
        if on_axis.any():
            j = np.argmax(np.where(on_axis, s, -np.inf))
            pts["peg_lowest"] = axis.point + s[j] * axis.direction
        else:
            pts["peg_lowest"] = chain[ks]
    s_all = (contour - axis.point) @ axis.direction
    pts["peg_axis_top"] = axis.point + s_all.min() * axis.direction
    return PegGeometry(left=left, right=right, axis=axis, points=pts, face=face)


def _polygon_center_affine(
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


def _chain_between(contour: np.ndarray, a: np.ndarray, b: np.ndarray, axis: Line) -> np.ndarray:
    """The contour arc from the point nearest ``a`` to the one nearest ``b`` that passes
    through the lowest point along ``axis``; shape (K, 2)."""
    ia = int(np.argmin(np.hypot(*(contour - a).T)))
    ib = int(np.argmin(np.hypot(*(contour - b).T)))
    n = len(contour)
    arc1 = contour[np.arange(ia, ia + ((ib - ia) % n) + 1) % n]
    arc2 = contour[np.arange(ib, ib + ((ia - ib) % n) + 1) % n][::-1]
    s1 = ((arc1 - axis.point) @ axis.direction).max()
    s2 = ((arc2 - axis.point) @ axis.direction).max()
    return arc1 if s1 >= s2 else arc2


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
    chain = _chain_between(contour, left_low, right_low, axis)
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
            if np.abs(_fit_line(both).distance(both)).max() < 1.0:
                segs[i : i + 2] = [both]
                merged = True
                break
    edges = []
    for seg in segs:
        if np.hypot(*(seg[-1] - seg[0])) < 5.0:
            continue
        edges.append(_fit_line(seg[1:-1]) if len(seg) >= 6 else _fit_line(seg))
    # model selection: which edges (dropping spurious ones at either end, where the
    # outline runs into the side lines) give the polyline that best explains the arc
    best = None
    for k0 in range(min(3, len(edges) + 1)):
        for k1 in range(min(3, len(edges) - k0 + 1)):
            inner = edges[k0 : len(edges) - k1]
            lines = [left, *inner, right]
            verts = []
            for la, lb in zip(lines[:-1], lines[1:], strict=True):
                x = la.intersect(lb)
                if x is None:
                    break
                verts.append(x)
            if len(verts) != len(lines) - 1:
                continue
            verts = np.array(verts)
            if len(verts) > max_vertices:
                continue
            off = max(np.hypot(*(chain - v).T).min() for v in verts)
            # a corner off the silhouette means a wrong edge set
            cost = _polyline_distance(chain, verts).mean() + 0.1 * len(verts) + max(0, off - 2)
            if best is None or cost < best[0]:
                best = (cost, verts)
    if best is None:
        raise SemanticError(
            "peg bottom outline does not fit a polygon with its corners on the silhouette "
            "(is the peg occluded?)"
        )
    verts = best[1]
    return verts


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

    evals, evecs = np.linalg.eigh(np.linalg.inv(plane))
    a0 = evecs @ np.diag(np.sqrt(evals)) @ evecs.T  # A A^T = Q^-1 (unit circle -> opening)
    ang = 2 * np.pi * np.arange(n_sides) / n_sides
    unit = np.column_stack([np.cos(ang), np.sin(ang)])
    if n_sides == 6:
        unit = unit  # circumradius 1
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
        d = _polyline_distance(chain, np.vstack([q, q[:1]]))
        # the side lines are support lines of the polygon: extreme vertex on each line
        dl = (q - left.point) @ nl
        dr = (q - right.point) @ nr
        sl = dl.max() if (dl.max() > -dl.min()) else dl.min()
        sr = dr.max() if (dr.max() > -dr.min()) else dr.min()
        return np.concatenate(
            [d / CONTOUR_SIGMA_PX, [sl / 0.5, sr / 0.5, x[4] / STRETCH_SIGMA, x[5] / STRETCH_SIGMA]]
        )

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
    d = _polyline_distance(chain, np.vstack([polygon(best.x), polygon(best.x)[:1]]))
    if np.median(d) > 1.0 or np.mean(d < 1.5) < 0.8:
        return None
    return best.x[2:4].copy()


def _polyline_distance(pts: np.ndarray, verts: np.ndarray) -> np.ndarray:
    """Distance of each point (N, 2) to the open polyline through verts (K, 2)."""
    if len(verts) < 2:
        return np.full(len(pts), np.inf)
    p, d = verts[:-1], np.diff(verts, axis=0)  # (K-1, 2) segment starts and vectors
    rel = pts[:, None, :] - p[None]  # (N, K-1, 2)
    t = np.clip((rel * d).sum(axis=2) / np.maximum((d * d).sum(axis=1), 1e-12), 0, 1)
    off = rel - t[..., None] * d
    return np.sqrt((off * off).sum(axis=2).min(axis=1))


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
        cost = _polyline_distance(chain, np.vstack([q, q[:1]])).mean()
        cost += 0.2 * np.linalg.norm(model_all[list(idx)] @ coef - verts, axis=1).mean()
        if hull is not None:
            h32 = hull.astype(np.float32).reshape(-1, 1, 2)
            out = [-cv2.pointPolygonTest(h32, (float(x), float(y)), True) for x, y in q]
            cost += sum(max(0.0, o - 1.0) for o in out)
        if best is None or cost < best[0]:
            best = (cost, coef[2])
    if return_cost:
        return best[1], best[0]
    return best[1]


def closed_polygon_vertices(contour: np.ndarray, n_sides: int) -> np.ndarray:
    """The n corners (in contour order) of a closed polygonal contour (M, 2), each the
    intersection of the lines fitted to its two edges; raises SemanticError."""
    c32 = contour.astype(np.float32).reshape(-1, 1, 2)
    peri = cv2.arcLength(c32, True)
    approx = None
    for frac in (0.01, 0.015, 0.02, 0.03, 0.04, 0.05, 0.07):
        a = cv2.approxPolyDP(c32, frac * peri / n_sides * 2, True).reshape(-1, 2)
        if len(a) == n_sides:
            approx = a.astype(float)
            break
    if approx is None:
        raise SemanticError(f"hole opening is not a {n_sides}-gon in this view")
    lines = []
    for i in range(n_sides):
        p, q = approx[i], approx[(i + 1) % n_sides]
        d = q - p
        length = np.hypot(*d)
        d = d / length
        u = (contour - p) @ d
        off = np.abs(Line(p, d).distance(contour))
        sel = (u > 0.15 * length) & (u < 0.85 * length) & (off < 2.0)
        lines.append(_fit_line(contour[sel]) if np.count_nonzero(sel) >= 4 else Line(p, d))
    verts = []
    for i in range(n_sides):
        x = lines[i - 1].intersect(lines[i])
        verts.append(approx[i] if x is None or np.hypot(*(x - approx[i])) > 5 else x)
    return np.array(verts)


def diagonals_intersection(verts: np.ndarray) -> np.ndarray:
    """Least-squares meeting point of the long diagonals V_i V_{i+n/2} of an even polygon
    image (n, 2): the image of its centre, exact under perspective."""
    n = len(verts)
    rows, rhs = [], []
    for i in range(n // 2):
        p, q = verts[i], verts[i + n // 2]
        d = (q - p) / np.hypot(*(q - p))
        nrm = np.array([-d[1], d[0]])
        rows.append(nrm)
        rhs.append(nrm @ p)
    x, *_ = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)
    return x


PROJECTIVE_TOUCH_PX = 1.0  # the fitted bottom polygon must touch both side lines this well
PROJECTIVE_SPREAD_PX = 0.75  # ... and explain the bottom outline this well (median)
PROJECTIVE_MAX_POINTS = 40  # outline points used by the fit (evenly subsampled)


@dataclass(frozen=True)
class HolePlane:
    """The hole fixture's top plane as one view sees it.

    conic: ``plane_conic`` (2, 2), the opening's ellipse (its foreshortening);
    homography: ``plane_homography`` (3, 3) for a polygonal opening, else None."""

    conic: np.ndarray
    homography: np.ndarray | None = None


def hole_plane(rim: np.ndarray, shape: str) -> HolePlane:
    """HolePlane from the opening's rim contour (M, 2) [px] and the hole's shape name."""
    n_sides = {"square": 4, "hexagon": 6}.get(shape)
    homography = None
    if n_sides is not None:
        try:
            homography = plane_homography(rim, n_sides)
        except SemanticError:
            homography = None
    return HolePlane(plane_conic(rim), homography)


def _unit_polygon(n_sides: int) -> np.ndarray:
    ang = 2 * np.pi * np.arange(n_sides) / n_sides
    return np.column_stack([np.cos(ang), np.sin(ang)])


def _apply_h(h: np.ndarray, pts: np.ndarray) -> np.ndarray:
    q = np.c_[pts, np.ones(len(pts))] @ h.T
    return q[:, :2] / q[:, 2:]


def plane_homography(hole_inner: np.ndarray, n_sides: int) -> np.ndarray:
    """Homography (3, 3) from the hole's top plane to the image, the plane in units of
    the opening's circumradius about its centre, fitted to a polygonal opening's rim
    contour (M, 2) [px] (corners first, then the whole rim); raises SemanticError.

    Every horizontal plane's image is this homography composed with a planar
    similarity: parallel planes share the vanishing line, and the homology between
    their images only scales and shifts the plane's coordinates. That makes the fit of
    the peg's bottom face (``_fit_polygon_projective``) exact under perspective."""
    from scipy.optimize import least_squares

    verts = closed_polygon_vertices(hole_inner, n_sides)
    unit = _unit_polygon(n_sides)
    h, _ = cv2.findHomography(unit, verts, 0)
    if h is None or abs(h[2, 2]) < 1e-12:
        raise SemanticError("degenerate hole opening: no homography to its corners")
    closed = np.vstack([unit, unit[:1]])

    def resid(x: np.ndarray) -> np.ndarray:
        return _polyline_distance(hole_inner, _apply_h(np.append(x, 1.0).reshape(3, 3), closed))

    r = least_squares(resid, (h / h[2, 2]).ravel()[:8], loss="soft_l1", f_scale=1.0, x_scale="jac")
    return np.append(r.x, 1.0).reshape(3, 3)


def _refine_robust(resid, x0: np.ndarray, *, iters: int = 6, f_scale: float = 3.0, tol=1e-4):
    """A few Levenberg-Marquardt steps on a soft-l1 loss (re-weighted least squares,
    forward-difference Jacobian) from a good start, until a step is below ``tol`` (in
    the units of x); None if it diverges."""

    def cost(rr: np.ndarray) -> float:
        return float(np.sum(np.sqrt(1 + (rr / f_scale) ** 2) - 1))

    x, lam = x0.copy(), 1e-3
    r = resid(x)
    for _ in range(iters):
        w = (1 + (r / f_scale) ** 2) ** -0.25  # square root of the soft-l1 IRLS weight
        h = 1e-6 * np.maximum(1.0, np.abs(x))
        jac = np.column_stack(
            [(resid(x + hi * e) - r) / hi for hi, e in zip(h, np.eye(len(x)), strict=True)]
        )
        jw, rw = jac * w[:, None], r * w
        a = jw.T @ jw
        step = np.linalg.solve(a + lam * np.diag(np.diag(a) + 1e-12), -(jw.T @ rw))
        r_new = resid(x + step)
        if cost(r_new) <= cost(r):
            x, r, lam = x + step, r_new, lam * 0.3
            if np.abs(step).max() < tol:
                break
        else:
            lam *= 10
    return x if np.all(np.isfinite(x)) else None


def _fit_polygon_projective(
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
    from scipy.optimize import least_squares

    if len(chain) > PROJECTIVE_MAX_POINTS:
        chain = chain[np.linspace(0, len(chain) - 1, PROJECTIVE_MAX_POINTS).round().astype(int)]
    unit = _unit_polygon(n_sides)
    nl = np.array([-left.direction[1], left.direction[0]])
    nr = np.array([-right.direction[1], right.direction[0]])
    nl = nl * np.sign((right.point - left.point) @ nl)  # both normals point inwards
    nr = nr * np.sign((left.point - right.point) @ nr)

    def polygon(x: np.ndarray) -> np.ndarray:
        cu, cv, sig, psi = x
        c, s = np.cos(psi), np.sin(psi)
        return _apply_h(homography, sig * unit @ np.array([[c, s], [-s, c]]) + [cu, cv])

    def lower_arc(q: np.ndarray) -> tuple[np.ndarray, float, float]:
        dl, dr = (q - left.point) @ nl, (q - right.point) @ nr
        il, ir = int(np.argmin(dl)), int(np.argmin(dr))
        n = len(q)
        a1 = q[np.arange(il, il + (ir - il) % n + 1) % n]
        a2 = q[np.arange(ir, ir + (il - ir) % n + 1) % n]
        # left corner first
        lower = a1 if (a1 @ axis.direction).mean() >= (a2 @ axis.direction).mean() else a2[::-1]
        return lower, dl[il], dr[ir]

    def resid(x: np.ndarray) -> np.ndarray:
        arc, dl, dr = lower_arc(polygon(x))
        d = _polyline_distance(chain, arc) / CONTOUR_SIGMA_PX
        return np.concatenate([d, [dl / 0.3, dr / 0.3]])

    def accept(x: np.ndarray) -> bool:
        arc, dl, dr = lower_arc(polygon(x))
        return (
            max(abs(dl), abs(dr)) <= PROJECTIVE_TOUCH_PX
            and np.median(_polyline_distance(chain, arc)) <= PROJECTIVE_SPREAD_PX
        )

    def fit(x0: np.ndarray, nfev: int):
        try:
            return least_squares(
                resid, x0, loss="soft_l1", f_scale=3.0, max_nfev=nfev, xtol=1e-5, ftol=1e-5
            )
        except ValueError:
            return None

    # warm start: a few damped Gauss-Newton steps from the last frame's solution
    x = _refine_robust(resid, np.asarray(hint, float)) if hint is not None else None
    if x is None or not accept(x):
        c0 = _apply_h(np.linalg.inv(homography), chain.mean(axis=0)[None])[0]
        width = abs((right.point - left.point) @ nl)
        tries = []
        for psi0 in np.linspace(0, 2 * np.pi / n_sides, 6, endpoint=False):
            x0 = np.array([c0[0], c0[1], 1.0, psi0])
            x0[2] = width / max(float(np.ptp(polygon(x0) @ nl)), 1e-9)  # scale: the sides' gap
            r = fit(x0, 12)
            if r is not None:
                tries.append(r)
        if not tries:
            return None
        best = fit(min(tries, key=lambda r: r.cost).x, 60)
        if best is None or not accept(best.x):
            return None
        x = best.x
    arc, _, _ = lower_arc(polygon(x))
    return _apply_h(homography, x[None, :2])[0], (arc[0], arc[-1]), x.copy()


def plane_conic(hole_inner: np.ndarray) -> np.ndarray:
    """Shape of a horizontal circle's image near the hole: the (2, 2) matrix Q of the
    ellipse fitted to the opening's rim, x^T Q x = 1 about its centre [1/px^2].

    (A regular polygon's fitted ellipse is the image of a circle too, by symmetry.)
    Used to give the peg's bottom face the same foreshortening as the hole's top."""
    if len(hole_inner) < 6:
        raise SemanticError("hole opening too small for an ellipse fit")
    (_, _), (w, h), ang = cv2.fitEllipseDirect(hole_inner.astype(np.float32))
    if min(w, h) <= 0:
        raise SemanticError("degenerate hole opening")
    t = np.radians(ang)
    rot = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    return rot @ np.diag([4.0 / w**2, 4.0 / h**2]) @ rot.T


def quarter_turn(conic: np.ndarray) -> np.ndarray:
    """J = A R90 A^-1 with A A^T = Q^-1: maps the image of a horizontal edge vector to the
    image of the perpendicular edge of the same length (for a plane of shape ``conic``)."""
    evals, evecs = np.linalg.eigh(np.linalg.inv(conic))
    a = evecs @ np.diag(np.sqrt(evals)) @ evecs.T
    r90 = np.array([[0.0, -1.0], [1.0, 0.0]])
    return a @ r90 @ np.linalg.inv(a)


def peg_points(
    contour: np.ndarray,
    shape: str,
    *,
    plane: HolePlane | None = None,
    image_size: tuple[int, int] | None = None,
) -> dict[str, np.ndarray]:
    """Named semantic points of a peg (see DESCRIPTIONS), each (2,) [px].

    image_size (width, height) [px] sharpens the test that the side lines are images of
    vertical edges (meeting below the image, near its vertical centre line)."""
    return peg_geometry(contour, shape, plane=plane, image_size=image_size).points


def hole_points(
    inner: list[np.ndarray],
    shape: str,
    *,
    occluder: np.ndarray | None = None,
    mask: np.ndarray | None = None,
    occlusion_margin_px: int = 3,
    min_visible: float = 0.6,
) -> dict[str, np.ndarray]:
    """Named semantic points of the hole opening from the red mask's inner contours.

    inner: inner contours of the fixture's mask, largest first, each (M, 2) [px].
    occluder: (H, W) bool mask of whatever may cover the rim (the peg), or None.
    mask: the fixture's (H, W) bool mask; with an occluder, the opening is taken from
    (mask | occluder) so a peg that cuts the red ring still leaves an inner contour.
    Raises SemanticError when the opening is not visible enough.
    """
    if mask is not None and occluder is not None and occluder.any():
        # the peg may cut the red ring: close it with the peg's pixels, whose rim points
        # then count as occluded
        from qpservo.perception.segmentation import contours_of, largest_component

        both, _ = largest_component(((mask | occluder) * 255).astype(np.uint8))
        _, inner = contours_of(both)
    if not inner or len(inner[0]) < 12:
        raise SemanticError(
            "hole fixture mask has no inner contour (the opening is not visible, or the "
            "hole's walls are segmented as red too)"
        )
    rim = inner[0]
    visible = np.ones(len(rim), bool)
    if occluder is not None and occluder.any():
        k = 2 * occlusion_margin_px + 3
        occ = cv2.dilate(occluder.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
        h, w = occ.shape
        ui = np.clip(np.round(rim[:, 0]).astype(int), 0, w - 1)
        vi = np.clip(np.round(rim[:, 1]).astype(int), 0, h - 1)
        visible = ~occ[vi, ui]
    frac = visible.mean()
    pts: dict[str, np.ndarray] = {}
    n_sides = {"square": 4, "hexagon": 6}.get(shape)
    if frac > 0.995 and n_sides is not None:
        verts = closed_polygon_vertices(rim, n_sides)
        center = diagonals_intersection(verts)
        vis = rim
    elif frac > 0.995:
        m = cv2.moments(rim.astype(np.float32))
        if m["m00"] <= 0:
            raise SemanticError("hole opening has zero area")
        center = np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])
        vis = rim
    elif shape == "cylinder" and frac >= min_visible and visible.sum() >= 12:
        (cx, cy), _, _ = cv2.fitEllipseDirect(rim[visible].astype(np.float32))
        center = np.array([cx, cy], float)
        vis = rim[visible]
    else:
        raise SemanticError(
            f"hole opening is {100 * (1 - frac):.0f}% occluded; cannot measure its centre"
        )
    pts["hole_top_center"] = center
    for name, idx in (
        ("hole_far_rim", np.argmin(vis[:, 1])),
        ("hole_near_rim", np.argmax(vis[:, 1])),
        ("hole_left_rim", np.argmin(vis[:, 0])),
        ("hole_right_rim", np.argmax(vis[:, 0])),
    ):
        pts[name] = vis[idx].astype(float)
    return pts
