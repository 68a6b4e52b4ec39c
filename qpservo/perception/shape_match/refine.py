"""Least-squares pose refinement on edge-point distances (sub-pixel, sub-degree).

Each template point is carried to the image by the current pose; the image edge is found
along the carried normal (the directional derivative's nearest peak, parabola-fitted) and
the pose (x, y, angle, scale_x, scale_y) is updated by weighted Gauss-Newton on the signed
point-to-edge distances, as HALCON's least-squares adjustment does.
"""

from __future__ import annotations

import numpy as np

from qpservo.perception.shape_match.pyramid import Level, sample_gradient


def carry(pose: np.ndarray, pts: np.ndarray, normals: np.ndarray):
    """Template points (N, 2) and normals (N, 2) at pose [x, y, angle_rad, sx, sy]:
    -> image points (N, 2), unit image normals (N, 2) (normals follow A^-T = R S^-1)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    r = np.array([[c, -s], [s, c]])
    sc = pose[3:5]
    q = (pts * sc) @ r.T + pose[:2]
    m = (normals / sc) @ r.T
    m /= np.maximum(np.linalg.norm(m, axis=-1, keepdims=True), 1e-12)
    return q, m


def as_affine(pose: np.ndarray) -> np.ndarray:
    """[x, y, angle, sx, sy] -> [x, y, a11, a12, a21, a22]."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    a = np.array([[c, -s], [s, c]]) @ np.diag(pose[3:5])
    return np.concatenate([pose[:2], a.ravel()])


def carry_many(poses: np.ndarray, pts: np.ndarray, normals: np.ndarray):
    """As :func:`carry` for poses (P, 5): -> points (P, N, 2), normals (P, N, 2)."""
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    ax, ay = pts[None, :, 0] * poses[:, 3:4], pts[None, :, 1] * poses[:, 4:5]
    q = np.stack([poses[:, :1] + c * ax - s * ay, poses[:, 1:2] + s * ax + c * ay], axis=-1)
    bx, by = normals[None, :, 0] / poses[:, 3:4], normals[None, :, 1] / poses[:, 4:5]
    m = np.stack([c * bx - s * by, s * bx + c * by], axis=-1)
    m /= np.maximum(np.linalg.norm(m, axis=-1, keepdims=True), 1e-12)
    return q, m


def edge_offsets(level: Level, q: np.ndarray, m: np.ndarray, *, search_px: int, sign: float):
    """Signed distance (N,) along m from q to the nearest image edge of the right polarity
    (sign +1: gradient along m, -1: against, 0: either), and a validity mask (N,)."""
    s = np.arange(-search_px, search_px + 1, dtype=float)
    pts = q[:, None, :] + s[None, :, None] * m[:, None, :]
    g, inside = sample_gradient(level, pts)
    gx, gy = g[..., 0], g[..., 1]
    d = gx * m[:, None, 0] + gy * m[:, None, 1]
    e = np.abs(d) if sign == 0 else sign * d
    norm = np.hypot(gx, gy)
    strong = (e > level.min_contrast) & (e > 0.8 * norm) & inside
    peak = np.zeros_like(strong)
    peak[:, 1:-1] = (e[:, 1:-1] >= e[:, :-2]) & (e[:, 1:-1] > e[:, 2:]) & strong[:, 1:-1]
    cost = np.where(peak, np.abs(s)[None, :] - 1e-3 * e / (e.max() + 1e-12), np.inf)
    k = np.argmin(cost, axis=1)
    ok = np.isfinite(cost[np.arange(len(q)), k])
    k = np.clip(k, 1, len(s) - 2)
    i = np.arange(len(q))
    e0, e1, e2 = e[i, k - 1], e[i, k], e[i, k + 1]
    den = e0 - 2 * e1 + e2
    frac = np.where(den < 0, 0.5 * (e0 - e2) / np.where(den < 0, den, -1.0), 0.0)
    return s[k] + np.clip(frac, -0.5, 0.5), ok


AFFINE_STEP = 0.12  # largest change of the affine map's matrix per iteration (Frobenius)
MIN_WEIGHT = 8.0  # a Gauss-Newton step needs at least this much total point weight
# the weight of a trusted point (refine_pose's trusted): a penalty weight, so the trusted points'
# edges are all but a hard constraint on the fit (the other points' robust weights are <= 1)
TRUSTED_WEIGHT = 100.0


def gauss_newton_step(j: np.ndarray, w: np.ndarray, r: np.ndarray, damping: np.ndarray):
    """The weighted least-squares step (K,) for Jacobian j (N, K), weights w (N,), residuals
    r (N,) and a damping added to the normal matrix (K, K); None when the points cannot
    determine it (too little weight left after the robust weights, e.g. most of the edge
    occluded, or a rank-deficient set such as the edge points of half a ring seen as a
    line): the refinement then stops where it is and the match is kept or dropped on its
    score, never raised as an error."""
    if not np.isfinite(r).all() or float(w.sum()) < MIN_WEIGHT:
        return None
    h = j.T @ (j * w[:, None]) + damping
    h += 1e-9 * np.trace(h) * np.eye(len(h))
    b = j.T @ (w * r)
    if not (np.isfinite(h).all() and np.isfinite(b).all()) or np.linalg.cond(h) > 1e12:
        return None
    return np.linalg.solve(h, b)


def dominant_sign(level: Level, q: np.ndarray, m: np.ndarray) -> float:
    """+1 / -1 when the image's gradients at the carried points q (N, 2) mostly point
    along / against the carried normals m (N, 2) (a clear majority of the points with an
    edge: 0.3 of the mean |cos| or more), else 0. Polarities "any" and "global" refine with
    this sign, so a hypothesis whose template edges sit between a thin ring's two edges
    cannot fit its outer edge to the ring's inner edge (the opposite polarity) and its
    inner edge to the outer one."""
    g, inside = sample_gradient(level, q)
    norm = np.hypot(g[..., 0], g[..., 1])
    strong = inside & (norm > level.min_contrast)
    if strong.sum() < 8:
        return 0.0
    cos = np.sum(g * m, axis=-1)[strong] / norm[strong]
    mean, mabs = float(np.mean(cos)), float(np.mean(np.abs(cos)))
    return float(np.sign(mean)) if abs(mean) >= 0.3 * mabs and mabs > 0 else 0.0


def robust_weights(r: np.ndarray, iteration: int) -> np.ndarray:
    """IRLS weights of point-to-edge residuals r [level px]: Cauchy on the first pass
    (wide basin), then Tukey's biweight (an occluder's edge a pixel off the expected one
    gets no weight) with a cut at 2.5 robust sigmas, not below 1.25 / 0.6 px."""
    sigma = 1.4826 * np.median(np.abs(r - np.median(r)))
    c = 2.5 * max(sigma, (1.0, 0.5)[min(iteration, 1)] if iteration < 2 else 0.25)
    if iteration == 0:
        return 1.0 / (1.0 + (r / c) ** 2)
    return np.where(np.abs(r) < c, (1.0 - (r / c) ** 2) ** 2, 0.0)


def refine_pose(
    level: Level,
    pts: np.ndarray,
    normals: np.ndarray,
    pose: np.ndarray,
    *,
    iterations: int,
    search_px: int,
    sign: float,
    fix_angle: bool,
    anisotropic: bool,
    scale_bounds: tuple,
    trusted: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """Refined pose (5,) and the fraction of template points that found an edge.
    trusted (N,) bool: points weighted ``TRUSTED_WEIGHT`` whatever their residual (the
    hypothesis that their edges are the object's, see :mod:`conflict`); None: robust
    weights for all."""
    pose = np.array(pose, float)
    frac = 0.0
    for it in range(iterations):
        q, m = carry(pose, pts, normals)
        if it == 0 and sign == 0:
            sign = dominant_sign(level, q, m)
        e, ok = edge_offsets(level, q, m, search_px=search_px, sign=sign)
        frac = float(ok.mean())
        if ok.sum() < 8:
            break
        c, s = np.cos(pose[2]), np.sin(pose[2])
        sp = pts * pose[3:5]
        rot_d = np.column_stack([-s * sp[:, 0] - c * sp[:, 1], c * sp[:, 0] - s * sp[:, 1]])
        dsx = np.column_stack([c * pts[:, 0], s * pts[:, 0]])
        dsy = np.column_stack([-s * pts[:, 1], c * pts[:, 1]])
        cols = [m[:, 0], m[:, 1]]
        if not fix_angle:
            cols.append(np.sum(m * rot_d, axis=1))
        if anisotropic:
            cols += [np.sum(m * dsx, axis=1), np.sum(m * dsy, axis=1)]
        else:
            cols.append(np.sum(m * (dsx + dsy), axis=1))
        j = np.column_stack(cols)[ok]
        w = robust_weights(e[ok], it)
        if trusted is not None:
            w = np.where(trusted[ok], TRUSTED_WEIGHT, w)
        delta = gauss_newton_step(j, w, e[ok], np.zeros((j.shape[1], j.shape[1])))
        if delta is None:
            break
        pose[:2] += delta[:2]
        k = 2
        if not fix_angle:
            pose[2] += delta[2]
            k = 3
        if anisotropic:
            pose[3:5] += delta[k : k + 2]
        else:
            pose[3:5] += delta[k]
        pose[3:5] = np.clip(pose[3:5], *scale_bounds)
        if np.max(np.abs(delta[:2])) < 1e-3 and it > 0:
            break
    return pose, frac


def carry_affine(t: np.ndarray, a: np.ndarray, pts: np.ndarray, normals: np.ndarray):
    """Template points and normals under a general affine map q = a p + t, a (2, 2)."""
    q = pts @ a.T + t
    det = float(np.linalg.det(a))
    if not np.isfinite(det) or abs(det) < 1e-12:
        raise ValueError(f"carry_affine: a degenerate affine map (det {det:.1e})")
    m = normals @ np.linalg.inv(a)
    m /= np.maximum(np.linalg.norm(m, axis=-1, keepdims=True), 1e-12)
    return q, m


def refine_affine(
    level: Level,
    pts: np.ndarray,
    normals: np.ndarray,
    t: np.ndarray,
    a: np.ndarray,
    *,
    iterations: int,
    search_px: int,
    sign: float,
    scale_bounds: tuple[float, float] = (0.05, 20.0),
    trusted: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Least squares over a general affine map (t (2,), a (2, 2)): the fit for a nearly
    symmetric template before its angle is known, where R(angle) diag(sx, sy) is singular
    (a ring's rotation has no signal, yet its ellipse is fully determined). Damped, so the
    unobservable rotation part stays where it is. The map's singular values (the ellipse's
    semi-axes) are kept within ``scale_bounds`` (low, high): without it the fit to a ring
    cut by a straight edge can collapse onto that edge (a line, every point aligned).
    trusted: as :func:`refine_pose`'s."""
    t, a = np.array(t, float), np.array(a, float)
    for it in range(iterations):
        q, m = carry_affine(t, a, pts, normals)
        if it == 0 and sign == 0:
            sign = dominant_sign(level, q, m)
        e, ok = edge_offsets(level, q, m, search_px=search_px, sign=sign)
        if ok.sum() < 8:
            break
        j = np.column_stack(
            [
                m[:, 0],
                m[:, 1],
                m[:, 0] * pts[:, 0],
                m[:, 0] * pts[:, 1],
                m[:, 1] * pts[:, 0],
                m[:, 1] * pts[:, 1],
            ]
        )[ok]
        r = e[ok]
        w = robust_weights(r, it)
        if trusted is not None:
            w = np.where(trusted[ok], TRUSTED_WEIGHT, w)
        damp = np.zeros((6, 6))
        damp[2:, 2:] = 1e-3 * np.trace((j[:, 2:] * w[:, None]).T @ j[:, 2:]) / 4 * np.eye(4)
        d = gauss_newton_step(j, w, r, damp)
        if d is None:
            break
        step = float(np.linalg.norm(d[2:]))
        if step > AFFINE_STEP:  # a trust region: a few wrong edges on a small level
            d *= AFFINE_STEP / step  # must not shear the ring in one jump
        a_new = clamp_axes(a + d[2:].reshape(2, 2), scale_bounds)
        if not np.linalg.det(a_new) > 1e-6 * max(np.linalg.det(a), 1e-12):
            break  # the map would fold (or vanish): keep the last valid one
        t += d[:2]
        a = a_new
    return t, a


def clamp_axes(a: np.ndarray, bounds: tuple[float, float]) -> np.ndarray:
    """The affine map a (2, 2) with its singular values clipped to bounds (low, high)."""
    u, sv, vt = np.linalg.svd(a)
    return (u * np.clip(sv, *bounds)) @ vt


def ellipse_axes(a: np.ndarray) -> tuple[float, float, float]:
    """The ellipse a (2, 2) maps the unit circle to, as R(phi) diag(s1, s2): phi [rad] in
    (-pi/4, pi/4] (s1 is the axis nearer to x), s1, s2 > 0 the semi-axes."""
    lam, vec = np.linalg.eigh(a @ a.T)
    phi = np.arctan2(vec[1, 1], vec[0, 1])  # the larger axis
    s1, s2 = np.sqrt(max(lam[1], 0.0)), np.sqrt(max(lam[0], 0.0))
    phi = (phi + np.pi / 2) % np.pi - np.pi / 2  # (-pi/2, pi/2]
    if phi > np.pi / 4:
        phi, s1, s2 = phi - np.pi / 2, s2, s1
    elif phi <= -np.pi / 4:
        phi, s1, s2 = phi + np.pi / 2, s2, s1
    return float(phi), float(s1), float(s2)
