"""The insertion's descent feed-forward, turned so that it leaves the servoed image
coordinates unchanged.

Above the rim, insertion descends at ``insertion_speed_m_s`` along ``insertion_axis``
while the law servoes ``u_peg = u_hole`` in both views. The points where both ``u`` are
those of the hole form a line through the hole point that is not the hole's axis: 1-3 deg
off it on the paper's trials (it depends on how the cameras look at the hole). Descending
along the axis, the peg leaves that line at ``speed * tan(tilt)`` (0.3-1 mm/s at 20 mm/s),
and the law, a first-order loop of gain ``k``, follows that ramp ``speed * tan(tilt) / k``
behind (0.2-0.5 mm at the rim at k = 2 /s): the peg reaches the rim that far off the hole.

:func:`image_neutral` turns the feed-forward within the plane normal to it so that the
servoed image rows do not see it (``J ff' = 0``): the descent follows the line along which
both ``u`` stay put, as the law's own (estimated) interaction matrices give it, and the law
corrects only its residual. The turn is the least-norm one and is bounded by
``max_tilt_rad``, so a poor early estimate cannot send the descent sideways. Below the rim
the phase servoes nothing (its mask is zero) and the descent is the axis itself.

Example::

    J_u = D_over_z[:, 0, :]                      # (2, 3) du/dp of both views [px/m]
    ff = image_neutral(np.array([0, 0, -0.02]), J_u, max_tilt_rad=0.1)
"""

from __future__ import annotations

import math

import numpy as np

#: the closed form needs the servoed rows' two columns in the plane this far from parallel
#: (Gram-Schmidt ``r22 > 1e-2 r11``: condition below ~100, the two agree to ~1e-14); closer,
#: the SVD pseudo-inverse decides the rank
_MIN_INDEPENDENCE = 1e-2


def image_neutral(ff: np.ndarray, J: np.ndarray, *, max_tilt_rad: float) -> np.ndarray:
    """``ff + d`` (3,) [m/s]: the feed-forward ``ff`` (3,) [m/s] plus the least-norm ``d``
    normal to ``ff`` with ``J (ff + d) = 0`` (least squares when no ``d`` reaches it), for
    the servoed image rows ``J`` (k, 3) [px/m]; ``|d| <= tan(max_tilt_rad) |ff|`` (a longer
    ``d`` is scaled back to that). ``ff`` is returned unchanged when it is zero or ``J`` has
    no row. Raises ValueError for a negative or non-finite ``max_tilt_rad``.

    With ``E`` (3, 2) an orthonormal basis of the plane normal to ``ff``,
    ``pinv(J P) = E pinv(J E)`` (``P = E E^T``), so ``d = -E pinv(J E) J ff``: a least
    squares in two unknowns, solved in closed form (two-column QR) when ``J E`` has full
    column rank, else by the SVD pseudo-inverse (``rcond`` 1e-9)."""
    if not (math.isfinite(max_tilt_rad) and 0.0 <= max_tilt_rad < 0.5 * math.pi):
        raise ValueError(f"max_tilt_rad must be in [0, pi/2), got {max_tilt_rad!r}")
    ff = np.asarray(ff, float)
    J = np.asarray(J, float).reshape(-1, 3)
    n = math.sqrt(ff @ ff)
    if n == 0.0 or J.shape[0] == 0:
        return ff.copy()
    a = ff / n
    E = _plane_basis(a)
    b = -(J @ ff)
    w = _full_rank_least_squares(J @ E, b)
    if w is None:
        P = np.eye(3) - np.outer(a, a)  # the plane normal to the feed-forward
        d = P @ (np.linalg.pinv(J @ P, rcond=1e-9) @ b)  # exactly normal to ff
    else:
        d = E @ w
    limit = math.tan(max_tilt_rad) * n
    nd = math.sqrt(d @ d)
    if nd > limit:
        d *= limit / nd
    return ff + d


def _plane_basis(a: np.ndarray) -> np.ndarray:
    """``E`` (3, 2): orthonormal columns normal to the unit vector ``a`` (3,)."""
    x, y, z = a.tolist()
    # cross a with the axis it is least aligned with
    if abs(x) <= abs(y) and abs(x) <= abs(z):
        e = (0.0, z, -y)  # a x (1, 0, 0)
    elif abs(y) <= abs(z):
        e = (-z, 0.0, x)  # a x (0, 1, 0)
    else:
        e = (y, -x, 0.0)  # a x (0, 0, 1)
    k = 1.0 / math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    e1 = (e[0] * k, e[1] * k, e[2] * k)
    e2 = (y * e1[2] - z * e1[1], z * e1[0] - x * e1[2], x * e1[1] - y * e1[0])  # a x e1
    return np.array([[e1[0], e2[0]], [e1[1], e2[1]], [e1[2], e2[2]]])


def _full_rank_least_squares(A: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """``argmin |A w - b|`` (2,) for ``A`` (k, 2) by Gram-Schmidt on its two columns, or
    None when they are (nearly) dependent or ``k < 2`` (the caller's SVD decides then)."""
    if A.shape[0] < 2:
        return None
    c1, c2 = A.T
    r11 = math.sqrt(c1 @ c1)
    if not r11 > 0.0:
        return None
    q1 = c1 / r11
    r12 = float(q1 @ c2)
    v = c2 - r12 * q1
    r22 = math.sqrt(v @ v)
    if not r22 > _MIN_INDEPENDENCE * max(r11, abs(r12)):
        return None
    w2 = float(v @ b) / (r22 * r22)
    w1 = (float(q1 @ b) - r12 * w2) / r11
    return np.array((w1, w2))
