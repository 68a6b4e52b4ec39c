"""What a template's edge points say about its symmetry: how much they constrain rotation,
where their normals meet (a ring's centre), which contours are circles and which points
lie on them."""

from __future__ import annotations

import numpy as np

from qpservo.perception.shape_match.contour import EdgeContour


def rotation_information(p: np.ndarray, n: np.ndarray) -> float:
    """How much edge constrains rotation once translation and scale are free [px of edge
    length whose normal is tangential]: the Schur complement of the rotation column in
    the refinement's normal matrix at the identity pose, over the mean squared radius."""
    jt = n[:, 0] * -p[:, 1] + n[:, 1] * p[:, 0]
    others = np.column_stack([n[:, 0], n[:, 1], n[:, 0] * p[:, 0], n[:, 1] * p[:, 1]])
    coef, *_ = np.linalg.lstsq(others, jt, rcond=None)
    resid = jt - others @ coef
    return float(resid @ resid / np.mean(np.sum(p**2, axis=1)))


def symmetry_centre(p: np.ndarray, n: np.ndarray) -> np.ndarray:
    """The point the normals pass closest to (a ring's centre), (2,) relative to ref:
    robust least squares on n x (p - c) = 0 (a key's tangential normals are outliers)."""
    a = np.column_stack([-n[:, 1], n[:, 0]])
    b = n[:, 0] * p[:, 1] - n[:, 1] * p[:, 0]
    w = np.ones(len(p))
    c = np.zeros(2)
    for _ in range(6):
        c = np.linalg.lstsq(a * w[:, None], b * w, rcond=None)[0]
        r = a @ c - b
        w = 1.0 / np.sqrt(1.0 + (r / 0.5) ** 2)
    return c


ROUND_SPREAD = 0.03  # a contour is circular if its radii's robust spread is under this share
ROUND_TOL = 0.05  # ... and its points within this share of its median radius are on the circle


def circle_fit(p: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Robust algebraic circle fit of points (N, 2): (centre (2,), radius, robust spread of
    the radii); a key on the contour (a notch, a tab) is left out as an outlier."""
    keep = np.ones(len(p), bool)
    c, r = p.mean(axis=0), 1.0
    for _ in range(4):
        q = p[keep]
        a = np.column_stack([2 * q, np.ones(len(q))])
        sol = np.linalg.lstsq(a, np.sum(q**2, axis=1), rcond=None)[0]
        c = sol[:2]
        r = float(np.sqrt(max(sol[2] + c @ c, 0.0)))
        d = np.linalg.norm(p - c, axis=1) - r
        sig = 1.4826 * float(np.median(np.abs(d[keep]))) + 1e-6
        keep = np.abs(d) < max(3 * sig, 0.01 * r)
        if keep.sum() < 8:
            break
    d = np.linalg.norm(p - c, axis=1) - r
    return c, r, 1.4826 * float(np.median(np.abs(d)))


def round_contours(contours: list[EdgeContour], ref: np.ndarray):
    """The circular contours of a template: [(index, centre (2,) rel. ref, radius)] for the
    contours whose radii about their fitted circle spread less than ``ROUND_SPREAD`` of it."""
    out = []
    for i, c in enumerate(contours):
        if len(c.points) < 16:
            continue
        centre, r, spread = circle_fit(c.points - ref)
        if r > 0 and spread < ROUND_SPREAD * r:
            out.append((i, centre, r))
    return out


def on_circle(p: np.ndarray, n: np.ndarray, centre: np.ndarray, r: float) -> np.ndarray:
    """(N,) bool: points (N, 2) of a circular contour (centre, radius r, in the points'
    units) that lie on its circle with a radial normal. A weakly keyed template (a ring
    with a hinge or notch) fits its ellipse on these alone before its angle is known: a
    separate key (the port's hinge block) would otherwise pull the fit, where on the upper
    pyramid levels it merges with the ring."""
    d = p - centre
    rr = np.linalg.norm(d, axis=1)
    sine = np.abs(n[:, 0] * d[:, 1] - n[:, 1] * d[:, 0]) / np.maximum(rr, 1e-9)
    return (np.abs(rr - r) < ROUND_TOL * r) & (sine < 0.4)
