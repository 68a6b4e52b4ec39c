"""A weakly keyed template (a ring with a small key: the refuelling port's hinge, a notch)
above and at its angle-sweep level: the angle sweep from an affine fit of its ring, and
the similarity fit of an isotropic one's ring before its angle is known."""

from __future__ import annotations

import numpy as np

from qpservo.perception.shape_match.pyramid import score
from qpservo.perception.shape_match.refine import as_affine, carry, carry_many, refine_pose


def sweep(level, lp, t, a, centre, arange, polarity, n_best: int = 3):
    """Full angle sweep (weakly keyed templates) from an affine fit (t (2,), a (2, 2)),
    turning the template about its symmetry centre (template px relative to ref, (2,)),
    which stays where the fit puts it. At each angle phi the scales are those of
    R(phi) diag(sx', sy') closest to the fitted ellipse a a^T. -> best poses (5,)."""
    step = 1.0 / max(lp.r_max, 1.0)
    span = arange[1] - arange[0]
    n = max(1, int(np.ceil(span / step)))
    angles = arange[0] + (np.arange(n) + 0.5) * span / n
    mm = a @ a.T
    ca, sa = np.cos(angles), np.sin(angles)
    sx = np.sqrt(ca * ca * mm[0, 0] + 2 * ca * sa * mm[0, 1] + sa * sa * mm[1, 1])
    sy = np.sqrt(sa * sa * mm[0, 0] - 2 * ca * sa * mm[0, 1] + ca * ca * mm[1, 1])
    c_img = t + a @ centre
    cx, cy = centre[0] * sx, centre[1] * sy
    poses = np.column_stack(
        [c_img[0] - (ca * cx - sa * cy), c_img[1] - (sa * cx + ca * cy), angles, sx, sy]
    )
    sub = np.zeros(len(lp.points), bool)
    sub[::4] = True
    pts, nrm = lp.points[sub | lp.key], lp.normals[sub | lp.key]
    q, m = carry_many(poses, pts, nrm)
    key = lp.key[sub | lp.key]
    sc = score(level, q, m, polarity)
    if key.any():
        sc = sc + score(level, q[:, key], m[:, key], polarity)
    out: list[np.ndarray] = []
    for i in np.argsort(-sc):
        if all(abs(np.angle(np.exp(1j * (angles[i] - o[2])))) > 20 * step for o in out):
            out.append(poses[i].copy())
        if len(out) >= n_best:
            break
    return out


def similarity_fit(level, lp, c: np.ndarray, *, it, rad, sign, bounds, polarity):
    """An isotropic, weakly keyed template above its sweep level (its angle not known
    yet): the position and one scale of its circular part, the affine candidate c (6,)'s
    rotation kept. -> (candidate (6,), eq. 2 score of the circular part, also its rank).

    Not a free affine fit: with an occluder across the ring (the refuelling port under the
    hose) a few-pixel ring on an upper level is two short arcs, which a free ellipse fits
    squashed and shifted (measured: 12 px off at full resolution, the true pose scoring
    0.71 and the found one 0.33). An isotropic model has no shear or anisotropy to fit;
    an anisotropic one keeps the free ellipse (a ring scaled 0.85 x 1.15 is no circle)."""
    a = c[2:].reshape(2, 2)
    angle = float(np.arctan2(a[1, 0] - a[0, 1], a[0, 0] + a[1, 1]))  # a's polar rotation
    s = float(np.sqrt(abs(np.linalg.det(a))))
    pts, nrm = lp.points[lp.round], lp.normals[lp.round]
    p, _ = refine_pose(
        level, pts, nrm, np.array([c[0], c[1], angle, s, s]), iterations=it, search_px=rad,
        sign=sign, fix_angle=True, anisotropic=False,
        scale_bounds=(float(np.min(bounds[0])), float(np.max(bounds[1]))),
    )  # fmt: skip
    q, m = carry(p, pts, nrm)
    sc = float(score(level, q, m, polarity))
    return as_affine(p), sc, sc
