"""The last refinement step: a homography instead of R diag(sx, sy).

A planar part seen by a camera whose optical axis is tilted from the part's normal is the
template under a projective map, not an affine one: a few degrees of tilt put the port's
edges ~0.3 px off the best affine fit (measured on the MuJoCo port renders: the matched
reference point 0.23 px median from the projected centre at up to 5 deg of tilt, 0.01 px
at none). So on level 0 the pose is refined once more over the 8 parameters of
H = [[a, b, tx], [c, d, ty], [g, h, 1]] (template points relative to ref), by the same
weighted Gauss-Newton on point-to-edge distances as :mod:`refine`; the match keeps it
when its eq. 2 score is not lower, and its contours and region follow H.
"""

from __future__ import annotations

import numpy as np

from qpservo.perception.shape_match.pyramid import Level, score
from qpservo.perception.shape_match.refine import (
    dominant_sign,
    edge_offsets,
    gauss_newton_step,
    robust_weights,
)


def pose_homography(pose: np.ndarray) -> np.ndarray:
    """[x, y, angle_rad, sx, sy] -> the (3, 3) homography of that similarity-like map."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    h = np.eye(3)
    h[:2, :2] = np.array([[c, -s], [s, c]]) @ np.diag(pose[3:5])
    h[:2, 2] = pose[:2]
    return h


def apply_homography(h: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Points (N, 2) -> H applied (N, 2)."""
    p = pts @ h[:2, :2].T + h[:2, 2]
    w = pts @ h[2, :2] + h[2, 2]
    return p / w[:, None]


def carry_homography(h: np.ndarray, pts: np.ndarray, normals: np.ndarray):
    """Template points and normals (N, 2) under H: image points (N, 2), unit image normals
    (N, 2) (carried by the inverse transpose of H's local Jacobian at each point), the
    homogeneous weights w (N,)."""
    w = pts @ h[2, :2] + h[2, 2]
    q = (pts @ h[:2, :2].T + h[:2, 2]) / w[:, None]
    # local Jacobian J = (A - q g^T) / w, g = (h20, h21); normals follow J^-T
    a = h[:2, :2][None] - q[:, :, None] * h[2, :2][None, None, :]
    det = a[:, 0, 0] * a[:, 1, 1] - a[:, 0, 1] * a[:, 1, 0]
    inv_t = (
        np.stack(
            [np.stack([a[:, 1, 1], -a[:, 1, 0]], -1), np.stack([-a[:, 0, 1], a[:, 0, 0]], -1)], 1
        )
        / det[:, None, None]
    )
    m = np.einsum("nij,nj->ni", inv_t, normals)
    m /= np.maximum(np.linalg.norm(m, axis=1, keepdims=True), 1e-12)
    return q, m, w


def refine_homography(
    level: Level,
    pts: np.ndarray,
    normals: np.ndarray,
    h: np.ndarray,
    *,
    iterations: int = 4,
    search_px: int = 2,
    sign: float = 0.0,
) -> np.ndarray:
    """Least squares over the homography's 8 parameters (h22 = 1), from h (3, 3); the
    projective terms are damped (a small part's perspective is weak: only the edges'
    curvature of the distortion tells them). -> refined (3, 3)."""
    h = np.array(h, float) / h[2, 2]
    t0 = h[:2, 2].copy()  # work in image coordinates about the start: a better conditioned
    shift = np.eye(3)  # normal matrix than about the image's corner
    shift[:2, 2] = -t0
    h = shift @ h
    damp = np.zeros((8, 8))
    for it in range(iterations):
        q, m, w = carry_homography(h, pts, normals)
        if it == 0 and sign == 0:
            sign = dominant_sign(level, q + t0, m)
        e, ok = edge_offsets(level, q + t0, m, search_px=search_px, sign=sign)
        if ok.sum() < 16:
            break
        x, y = pts[:, 0] / w, pts[:, 1] / w
        mx, my = m[:, 0], m[:, 1]
        proj = -(mx * q[:, 0] + my * q[:, 1])
        j = np.column_stack([mx * x, mx * y, mx / w, my * x, my * y, my / w, proj * x, proj * y])[
            ok
        ]
        r = e[ok]
        wt = robust_weights(r, it + 1)
        damp[6:, 6:] = 1e-3 * np.trace((j[:, :6] * wt[:, None]).T @ j[:, :6]) / 6 * np.eye(2)
        d = gauss_newton_step(j, wt, r, damp)
        if d is None:
            break
        h = h + np.array([[d[0], d[1], d[2]], [d[3], d[4], d[5]], [d[6], d[7], 0.0]])
        if np.max(np.abs(d[[2, 5]])) < 1e-4:
            break
    shift[:2, 2] = t0
    return shift @ h


def better_homography(level: Level, pts, normals, pose: np.ndarray, polarity: str, sign):
    """The pose's homography refined, if it scores at least as well as the pose on this
    level (eq. 2, ``polarity``); else the pose's own. -> (3, 3)."""
    h0 = pose_homography(pose)
    sub = slice(None, None, 2)  # every other point: the 8 parameters are well determined
    h = refine_homography(level, pts[sub], normals[sub], h0, iterations=2, sign=sign)
    if not np.all(np.isfinite(h)):
        return h0
    q0, m0, _ = carry_homography(h0, pts, normals)
    q1, m1, _ = carry_homography(h, pts, normals)
    if float(score(level, q1, m1, polarity)) + 1e-4 < float(score(level, q0, m0, polarity)):
        return h0
    return h
