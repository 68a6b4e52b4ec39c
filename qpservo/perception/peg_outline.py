"""A peg silhouette's straight sides, its axis and its bottom outline.

The silhouette of a vertical prism or cylinder is bounded by two straight side lines and,
at the bottom, by the near half of the bottom face's outline. The sides are images of
vertical edges, so (camera looking down, no roll) they converge downwards to a vanishing
point below the image, or are parallel.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from qpservo.perception.geometry import Line, fit_line
from qpservo.perception.points import SemanticError


def side_lines(
    contour: np.ndarray,
    *,
    image_size: tuple[int, int] | None = None,
    max_tilt_deg: float = 40.0,
    min_len_frac: float = 0.15,
    max_roll_deg: float = 8.0,
    bridge_dents: bool = False,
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
    ``bridge_dents``: the contour is a learned mask's (see ``_side_candidates``).
    """
    v_top, v_bot = contour[:, 1].min(), contour[:, 1].max()
    height = v_bot - v_top
    cand = _side_candidates(
        contour,
        max_tilt_deg=max_tilt_deg,
        min_len=min_len_frac * height,
        bridge_dents=bridge_dents,
    )
    v_lim = float(image_size[1]) if image_size else v_bot + 2 * height
    best = _lowest_vertical_pair(cand, v_lim, image_size=image_size, max_roll_deg=max_roll_deg)
    if best is None:
        raise SemanticError(
            "peg silhouette has no two straight sides converging downwards (is the peg "
            "upright and unoccluded?)"
        )
    found = sorted(best, key=lambda pq: pq[0][0] + pq[1][0])  # left first
    left, right = (_side_line(contour, p, q) for p, q in found)
    return left, right


#: a hull edge (p, q) (each (2,) [px]) and the line through it
_Edge = tuple[np.ndarray, np.ndarray, Line]


def _side_candidates(
    contour: np.ndarray, *, max_tilt_deg: float, min_len: float, bridge_dents: bool = False
) -> dict[str, list[_Edge]]:
    """The long near-vertical edges of the contour's (simplified) convex hull, left and
    right of the contour's mean column. With ``bridge_dents`` (a learned mask, whose stray
    pixels along a finger make bumps of a few px that tilt a hull edge), a hull edge that
    bridges a dent of the contour is replaced by the longest straight run of the contour
    under it (``_longest_straight_arc``); an edge the contour follows is kept as it is. (An
    HSV mask's dents are occlusions, a finger over a side: its hull edges are kept.) An
    edge then shorter than ``min_len`` counts by the straight contour run it lies on
    (``straight_run``), and is replaced by it."""
    hull = cv2.convexHull(contour.astype(np.float32)).reshape(-1, 2).astype(float)
    poly = cv2.approxPolyDP(hull.astype(np.float32).reshape(-1, 1, 2), 1.0, True)
    poly = poly.reshape(-1, 2).astype(float)
    n = len(poly)
    at = _contour_index(contour, poly) if bridge_dents else None
    cu = contour[:, 0].mean()
    cand: dict[str, list[_Edge]] = {"left": [], "right": []}

    def add(p: np.ndarray, q: np.ndarray) -> None:
        side = "left" if (p[0] + q[0]) / 2 < cu else "right"
        cand[side].append((p, q, fit_line(np.array([p, q]))))

    short: set[int] = set()  # the hull edges (by index) dropped as near-vertical but short
    for i in range(n):
        p, q = poly[i], poly[(i + 1) % n]
        if at is not None:
            arc = _arc_under(contour, at, i)
            if len(arc) > 2 and np.abs(fit_line(np.array([p, q])).distance(arc)).max() > BRIDGE_PX:
                p, q = _longest_straight_arc(arc)
        edge = _long_vertical(contour, p, q, max_tilt_deg=max_tilt_deg, min_len=min_len)
        if edge is not None:
            add(*edge)
        elif _tilt_deg(q - p) <= max_tilt_deg:
            short.add(i)
    if at is not None:  # a learned mask: a side split in two by a pixel step (split_side)
        for i in sorted(short):
            if (i + 1) % n not in short:
                continue
            merged = split_side(contour, poly, at, i)
            if merged is not None and _long_vertical(
                contour, *merged, max_tilt_deg=max_tilt_deg, min_len=min_len
            ):
                add(*merged)
    return cand


def _tilt_deg(d: np.ndarray) -> float:
    """The angle [deg] of the direction ``d`` (2,) from the image's vertical."""
    return float(np.degrees(np.arctan2(abs(d[0]), abs(d[1]))))


def _long_vertical(
    contour: np.ndarray, p: np.ndarray, q: np.ndarray, *, max_tilt_deg: float, min_len: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """The hull edge (p, q) as a side candidate's ends, or None: near-vertical (within
    ``max_tilt_deg``) and at least ``min_len`` long, itself or by the straight contour run
    it lies on (a side shortened by the hull's simplification, ``straight_run``)."""
    if _tilt_deg(q - p) > max_tilt_deg:
        return None
    if np.hypot(*(q - p)) >= min_len:
        return p, q
    run = straight_run(contour, p, q)
    if run is None or np.hypot(*(run[1] - run[0])) < min_len:
        return None
    return run


def split_side(
    contour: np.ndarray, poly: np.ndarray, at: np.ndarray, i: int
) -> tuple[np.ndarray, np.ndarray] | None:
    """Two consecutive short near-vertical edges of the simplified hull ``poly`` (K, 2)
    (vertices ``i``, ``i + 1``, ``i + 2``; ``at`` their contour indices) that are one side
    of a learned mask, split by a one-pixel step (a dark gap or a shadow pixel labelled
    object along part of it): the ends (2,), (2,) of the line fitted to the contour under
    both, in the hull's order, when every contour point there is within ``SPLIT_TOL_PX``
    of it; else None."""
    n = len(poly)
    arc = np.vstack([_arc_under(contour, at, i), _arc_under(contour, at, (i + 1) % n)])
    if len(arc) < 4:
        return None
    line = fit_line(arc)
    if np.abs(line.distance(arc)).max() > SPLIT_TOL_PX:
        return None
    s = (arc - line.point) @ line.direction
    ends = line.point + s.min() * line.direction, line.point + s.max() * line.direction
    p, r = poly[i], poly[(i + 2) % n]
    return ends if (ends[0] - p) @ (r - p) <= (ends[1] - p) @ (r - p) else ends[::-1]


def straight_run(
    contour: np.ndarray, p: np.ndarray, q: np.ndarray, *, tol_px: float = 0.5, gap_px: float = 3.0
) -> tuple[np.ndarray, np.ndarray] | None:
    """The straight stretch of the contour (N, 2) that the hull edge (p, q) lies on, as its
    two ends (2,) [px] (in the order p, q), or None: the line refitted to the contour
    points along the edge, and the longest run of contour points within ``tol_px`` of it,
    without a gap over ``gap_px`` along it, that overlaps the edge.

    The simplified hull (``approxPolyDP``, 1 px) cuts a blunt corner (a side meeting the
    bottom outline at ~20 deg) with a chord, so its edge can be several px shorter than
    the straight side it comes from: a side that is short to begin with (its top hidden by
    a finger) then fails a length test that the contour itself passes. A chord is not on
    the contour (up to the simplification's 1 px off it), so its own run is short."""
    d = q - p
    length = float(np.hypot(*d))
    if length == 0.0:
        return None
    e = d / length
    rel = contour - p
    s, off = rel @ e, rel[:, 0] * e[1] - rel[:, 1] * e[0]
    along = (np.abs(off) < 1.0) & (s >= 0.0) & (s <= length)
    if np.count_nonzero(along) < 3:
        return None
    line = fit_line(contour[along])
    direction = line.direction * np.sign(line.direction @ e)  # from p towards q
    near = np.abs(line.distance(contour)) < tol_px
    t = np.sort((contour[near] - line.point) @ direction)
    t_p, t_q = (p - line.point) @ direction, (q - line.point) @ direction
    best = None
    for run in np.split(t, np.nonzero(np.diff(t) > gap_px)[0] + 1):
        if len(run) and run[-1] >= t_p and run[0] <= t_q:  # overlaps the edge
            if best is None or run[-1] - run[0] > best[1] - best[0]:
                best = (run[0], run[-1])
    if best is None:
        return None
    return line.point + best[0] * direction, line.point + best[1] * direction


#: a hull edge farther than this from some contour point between its ends bridges a dent
#: [px] (the side refit takes the contour within 1.5 px of the edge)
BRIDGE_PX = 1.5
#: tolerance of the straight runs under a bridging hull edge [px]
RUN_TOL_PX = 1.0
#: two short hull edges are one side split by a pixel step (``split_side``) when the
#: contour under both is within this of one line [px]
SPLIT_TOL_PX = 1.5


def _contour_index(contour: np.ndarray, verts: np.ndarray) -> np.ndarray:
    """Index into ``contour`` (N, 2) of each hull vertex (K, 2) (the hull's vertices are
    contour points, rounded to float32)."""
    d = np.hypot(contour[None, :, 0] - verts[:, None, 0], contour[None, :, 1] - verts[:, None, 1])
    return np.argmin(d, axis=1)


def _arc_under(contour: np.ndarray, at: np.ndarray, i: int) -> np.ndarray:
    """The contour points (M, 2) between hull vertices i and i + 1 (indices ``at``): the
    arc between them that holds no other hull vertex."""
    n, k = len(contour), len(at)
    a, b = int(at[i]), int(at[(i + 1) % k])
    fwd = np.arange(a, a + (b - a) % n + 1) % n
    others = np.setdiff1d(at, [a, b])
    if np.isin(others, fwd).any():
        fwd = np.arange(b, b + (a - b) % n + 1) % n
    return contour[fwd]


def _longest_straight_arc(arc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ends (2,), (2,) [px] of the longest straight run of a contour arc (M, 2): the
    longest segment of its Douglas-Peucker polyline at ``RUN_TOL_PX``, its ends projected
    onto the line fitted to the arc's points along it."""
    poly = cv2.approxPolyDP(arc.astype(np.float32).reshape(-1, 1, 2), RUN_TOL_PX, False)
    ends = _contour_index(arc, poly.reshape(-1, 2).astype(float))
    j = int(np.argmax(np.hypot(*np.diff(arc[ends], axis=0).T)))
    pts = arc[ends[j] : ends[j + 1] + 1]
    line = fit_line(pts)
    s = (pts - line.point) @ line.direction
    return line.point + s.min() * line.direction, line.point + s.max() * line.direction


def _lowest_vertical_pair(
    cand: dict[str, list[_Edge]],
    v_lim: float,
    *,
    image_size: tuple[int, int] | None,
    max_roll_deg: float,
) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None:
    """The left and right edges that can be images of two vertical edges (parallel, or
    meeting below ``v_lim`` near the vertical centre line of an upright camera) and sit
    lowest (long edges preferred): ((p, q) left, (p, q) right), or None."""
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
    return None if best is None else (best[1], best[2])


def _side_line(contour: np.ndarray, p: np.ndarray, q: np.ndarray) -> tuple[Line, np.ndarray]:
    """The side's line refitted to the contour points along the hull edge (p, q), grown
    from its bottom, and a rough bottom corner a little above the edge's lower end (so the
    bottom arc starts on the side line and the corner is found by intersection)."""
    rough = fit_line(np.array([p, q]))
    s = (contour - rough.point) @ rough.direction
    sp, sq = sorted(((p - rough.point) @ rough.direction, (q - rough.point) @ rough.direction))
    sel = (np.abs(rough.distance(contour)) < 1.5) & (s > sp + 2) & (s < sq - 2)
    pts = contour[sel] if np.count_nonzero(sel) >= 4 else np.array([p, q])
    line = grow_from_bottom(pts, rough) if len(pts) >= 16 else fit_line(pts)
    low_end = p if p[1] > q[1] else q
    s_low = (low_end - line.point) @ line.direction
    return line, line.point + (s_low - 6.0) * line.direction


def grow_from_bottom(pts: np.ndarray, rough: Line, *, tol: float = 0.6) -> Line:
    """Line through a side's contour points (N, 2), grown upwards from its lowest part:
    the top of a side may be an occluding finger's edge a pixel or two off the side's
    line, and the lower end, next to the bottom face, matters most."""
    order = np.argsort(-((pts - rough.point) @ rough.direction))  # lowest first
    pts = pts[order]
    n0 = max(8, len(pts) // 3)
    line = fit_line(pts[:n0])
    d = np.abs(line.distance(pts))
    bad = np.nonzero(d[n0:] > tol)[0]
    # stop at the first of three consecutive points off the line
    runs = [b for b in bad if {b, b + 1, b + 2} <= set(bad)]
    end = n0 + (runs[0] if runs else len(pts) - n0)
    return fit_line(pts[:end])


@dataclass(frozen=True)
class PegGeometry:
    """Intermediate geometry of a peg silhouette (all in pixels)."""

    left: Line
    right: Line
    axis: Line
    points: dict[str, np.ndarray]
    face: np.ndarray | None = None  # projective bottom-face fit (c_x, c_y, sigma, psi), if any


def axis_of(left: Line, right: Line, v_levels: tuple[float, float]) -> Line:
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


def bottom_chain(contour: np.ndarray, axis: Line, left: Line, right: Line, *, margin: float):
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


def chain_between(contour: np.ndarray, a: np.ndarray, b: np.ndarray, axis: Line) -> np.ndarray:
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
