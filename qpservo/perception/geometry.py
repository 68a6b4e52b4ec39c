"""Image geometry the semantic points are built from: lines, polylines, polygons, conics,
homographies, and a small robust least-squares refinement."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from qpservo.perception.points import SemanticError

MIN_HORIZON_DISTANCE = 3.0  # the horizon lies this many outer radii from the centre, or more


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


def fit_line(pts: np.ndarray) -> Line:
    vx, vy, x0, y0 = cv2.fitLine(pts.astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).ravel()
    d = np.array([vx, vy], float)
    if d[1] < 0:  # orient downwards (+v)
        d = -d
    return Line(np.array([x0, y0], float), d / np.linalg.norm(d))


def polyline_distance(pts: np.ndarray, verts: np.ndarray) -> np.ndarray:
    """Distance of each point (N, 2) to the open polyline through verts (K, 2)."""
    if len(verts) < 2:
        return np.full(len(pts), np.inf)
    # per coordinate (N, K-1) arrays: the same operations, in the same order, as on the
    # (N, K-1, 2) stack, without its reductions over the last axis
    px, py = pts[:, 0, None], pts[:, 1, None]
    x0, y0 = verts[:-1, 0], verts[:-1, 1]  # segment starts (K-1,)
    dx, dy = verts[1:, 0] - x0, verts[1:, 1] - y0  # segment vectors (K-1,)
    rx, ry = px - x0, py - y0
    t = (rx * dx + ry * dy) / np.maximum(dx * dx + dy * dy, 1e-12)
    t = np.minimum(np.maximum(t, 0.0), 1.0)
    ox, oy = rx - t * dx, ry - t * dy
    return np.sqrt((ox * ox + oy * oy).min(axis=1))


def unit_polygon(n_sides: int) -> np.ndarray:
    ang = 2 * np.pi * np.arange(n_sides) / n_sides
    return np.column_stack([np.cos(ang), np.sin(ang)])


def apply_homography(h: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Points (N, 2) mapped by the homography h (3, 3), shape (N, 2)."""
    x = np.ones((len(pts), 3))
    x[:, :2] = pts
    q = x @ h.T
    return q[:, :2] / q[:, 2:]


def refine_robust(resid, x0: np.ndarray, *, iters: int = 6, f_scale: float = 3.0, tol=1e-4):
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


def closed_polygon_vertices(contour: np.ndarray, n_sides: int) -> np.ndarray:
    """The n corners (in contour order) of a closed polygonal contour (M, 2), each the
    intersection of the lines fitted to its two edges; raises SemanticError."""
    approx = polygon_approx(contour, n_sides)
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
        lines.append(fit_line(contour[sel]) if np.count_nonzero(sel) >= 4 else Line(p, d))
    verts = []
    for i in range(n_sides):
        x = lines[i - 1].intersect(lines[i])
        verts.append(approx[i] if x is None or np.hypot(*(x - approx[i])) > 5 else x)
    return np.array(verts)


POLYGON_TOLERANCES = (0.01, 0.015, 0.02, 0.03, 0.04, 0.05, 0.07)  # x perimeter / (n / 2)


def polygon_approx(contour: np.ndarray, n_sides: int) -> np.ndarray | None:
    """n contour points (n, 2) (in contour order) that are the corners of an n-gon the
    closed contour (M, 2) [px] stays within ``eps`` of, for the smallest tolerance eps in
    ``POLYGON_TOLERANCES`` (a fraction of the perimeter over n / 2) that has one; None when
    none has.

    At each eps: Douglas-Peucker's polygon when it has n vertices; else, when it has
    more, its vertices thinned to n (each time the one whose removal leaves the smallest
    deviation) if the contour is still within eps of the thinned polygon. Douglas-Peucker
    is greedy: a corner cut off by a chamfer (a learned mask's) can cost it two vertices
    at any eps; the thinning finds the n-gon within the same eps."""
    c32 = contour.astype(np.float32).reshape(-1, 1, 2)
    peri = cv2.arcLength(c32, True)
    dps = [
        cv2.approxPolyDP(c32, f * peri / n_sides * 2, True).reshape(-1, 2)
        for f in POLYGON_TOLERANCES
    ]
    for a in dps:  # Douglas-Peucker alone first: its polygon whenever it has one
        if len(a) == n_sides:
            return a.astype(float)
    c = contour.astype(np.float64)
    for f, a in zip(POLYGON_TOLERANCES, dps, strict=True):
        if len(a) > n_sides:
            eps = f * peri / n_sides * 2
            d = np.linalg.norm(c[None, :, :] - a[:, None, :].astype(np.float64), axis=2)
            idx = sorted(set(np.argmin(d, axis=1).tolist()))
            idx = _thin_polygon(c, idx, n_sides)
            if (
                len(idx) == n_sides
                and max(_span_deviation(c, idx[i - 1], idx[i]) for i in range(n_sides)) <= eps
            ):
                return c[idx]
    return None


def _span_deviation(c: np.ndarray, i: int, j: int) -> float:
    """Largest distance [px] of the closed contour's points c[i..j] (cyclic) from the
    chord c[i] c[j]."""
    k = np.arange(i, i + (j - i) % len(c) + 1) % len(c)
    d = c[j] - c[i]
    rel = c[k] - c[i]
    length = float(np.hypot(*d))
    if length < 1e-9:
        return float(np.hypot(rel[:, 0], rel[:, 1]).max())
    return float(np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0]).max() / length)


def _thin_polygon(c: np.ndarray, idx: list[int], n: int) -> list[int]:
    """Drop vertices (indices into the contour c, in order) until n are left, each time
    the one whose neighbours' chord passes closest to the contour between them."""
    idx = list(idx)
    while len(idx) > n:
        cost = [_span_deviation(c, idx[i - 1], idx[(i + 1) % len(idx)]) for i in range(len(idx))]
        del idx[int(np.argmin(cost))]
    return idx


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


def fit_ellipse(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ellipse through points (N, 2) [px] (direct least squares): its centre (2,) and its
    shape Q (2, 2), (x - c)^T Q (x - c) = 1 [1/px^2]; raises SemanticError."""
    if len(pts) < 6:
        raise SemanticError(f"too few points ({len(pts)}) for an ellipse fit")
    (cx, cy), (w, h), ang = cv2.fitEllipseDirect(pts.astype(np.float32))
    if not min(w, h) > 0:
        raise SemanticError("degenerate ellipse fit")
    t = np.radians(ang)
    rot = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    return np.array([cx, cy], float), rot @ np.diag([4.0 / w**2, 4.0 / h**2]) @ rot.T


def ellipse_conic(center: np.ndarray, shape: np.ndarray) -> np.ndarray:
    """The (3, 3) conic x^T C x = 0 (x = [u, v, 1]) of the ellipse (x - c)^T Q (x - c) = 1
    (``center`` (2,), ``shape`` Q (2, 2)), negative inside."""
    qc = shape @ center
    return np.block([[shape, -qc[:, None]], [-qc[None], np.array([[center @ qc - 1.0]])]])


def pole_center(center: np.ndarray, shape: np.ndarray, horizon: np.ndarray) -> np.ndarray:
    """Image (2,) [px] of the centre of a circle whose image is the ellipse (``center``
    (2,), ``shape`` Q (2, 2), see ``fit_ellipse``) in a plane whose vanishing line is
    ``horizon`` (3,), a u + b v + c = 0: the pole of the vanishing line, which under
    perspective is not the ellipse's centre (it lies b^2 / D towards the horizon, b the
    semi-axis towards it, D the distance to it). Without perspective (the line at
    infinity) it is the centre."""
    n, k = horizon[:2], float(horizon[:2] @ center + horizon[2])
    if abs(k) < 1e-9:
        raise SemanticError("the ellipse's centre lies on the vanishing line")
    return center - np.linalg.solve(shape, n) / k


def horizon_of_concentric(
    center: np.ndarray, shape: np.ndarray, arc: np.ndarray, *, f_scale_px: float = 0.5
) -> np.ndarray | None:
    """The vanishing line (3,) of the plane of two concentric circles: the inner one's image
    is the ellipse (``center``, ``shape``), ``arc`` (K, 2) [px] are points of the outer one's
    image (any part of it). The outer image conic is C_in - n n^T with n parallel to the
    vanishing line (the pencil of concentric circles), so n (3 numbers) is fitted to the
    arc (Sampson distance, robust loss) from the affine start n = (0, 0, R/r - ...).
    None when the arc is too short or the fit does not explain it."""
    from scipy.optimize import least_squares

    if len(arc) < 12:
        return None
    c_in = ellipse_conic(center, shape)
    x = np.c_[arc, np.ones(len(arc))]
    s = max(float(np.abs(arc - center).max()), 1.0)  # scale n's linear part to pixels
    k0 = np.sqrt(max(float(np.median(np.einsum("ni,ij,nj->n", x, c_in, x))), 1e-6))

    def resid(p: np.ndarray) -> np.ndarray:
        n = np.array([p[0] / s, p[1] / s, p[2] - (p[0] * center[0] + p[1] * center[1]) / s])
        c = c_in - np.outer(n, n)
        alg = np.einsum("ni,ij,nj->n", x, c, x)
        grad = 2 * (x @ c)[:, :2]
        return alg / np.maximum(np.linalg.norm(grad, axis=1), 1e-12)

    r = least_squares(resid, np.array([0.0, 0.0, k0]), loss="soft_l1", f_scale=f_scale_px)
    if not r.success or np.median(np.abs(r.fun)) > 0.5:
        return None
    p = r.x
    line = np.array([p[0] / s, p[1] / s, p[2] - (p[0] * center[0] + p[1] * center[1]) / s])
    # a camera that sees the outer circle from above has its horizon far outside it (the
    # fixture spans a few degrees of view): a line through or near it is a bad fit
    dist = abs(line @ np.r_[center, 1.0]) / max(float(np.hypot(*line[:2])), 1e-12)
    return line if dist > MIN_HORIZON_DISTANCE * s else None


def circle_homography(center: np.ndarray, shape: np.ndarray, horizon: np.ndarray) -> np.ndarray:
    """Homography (3, 3) from a horizontal plane, in units of a circle's radius about its
    centre, to the image, given the circle's image (the ellipse ``center`` (2,), ``shape``
    Q (2, 2)) and the plane's vanishing line ``horizon`` (3,): P sends the horizon to
    infinity (leaving the circle's image an ellipse, the affine image of the circle), the
    ellipse's affine map A sends the unit circle onto it, H = P^-1 A. Fixed up to a rotation
    of the plane, which a circle does not have; as ``plane_homography`` for a polygon."""
    ln = horizon / horizon[2] if abs(horizon[2]) > 1e-12 else horizon
    p = np.array([[1.0, 0, 0], [0, 1.0, 0], ln])
    if abs(np.linalg.det(p)) < 1e-12:
        raise SemanticError("the vanishing line passes through the image origin")
    c3 = ellipse_conic(center, shape)
    pinv = np.linalg.inv(p)
    cp = pinv.T @ c3 @ pinv  # the conic after P
    q = cp[:2, :2]
    c = -np.linalg.solve(q, cp[:2, 2])
    k = c @ q @ c - cp[2, 2]  # (x - c)^T Q (x - c) = k
    if not k > 0 or np.linalg.det(q) <= 0:
        raise SemanticError("the circle's image is not an ellipse after rectification")
    evals, evecs = np.linalg.eigh(q / k)
    a = evecs @ np.diag(1.0 / np.sqrt(evals)) @ evecs.T  # A A^T = (Q / k)^-1
    return pinv @ np.block([[a, c[:, None]], [np.zeros((1, 2)), np.ones((1, 1))]])
