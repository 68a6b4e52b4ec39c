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

import numpy as np


def image_neutral(ff: np.ndarray, J: np.ndarray, *, max_tilt_rad: float) -> np.ndarray:
    """``ff + d`` (3,) [m/s]: the feed-forward ``ff`` (3,) [m/s] plus the least-norm ``d``
    normal to ``ff`` with ``J (ff + d) = 0`` (least squares when no ``d`` reaches it), for
    the servoed image rows ``J`` (k, 3) [px/m]; ``|d| <= tan(max_tilt_rad) |ff|`` (a longer
    ``d`` is scaled back to that). ``ff`` is returned unchanged when it is zero or ``J`` has
    no row. Raises ValueError for a negative or non-finite ``max_tilt_rad``."""
    if not (np.isfinite(max_tilt_rad) and 0.0 <= max_tilt_rad < 0.5 * np.pi):
        raise ValueError(f"max_tilt_rad must be in [0, pi/2), got {max_tilt_rad!r}")
    ff = np.asarray(ff, float)
    J = np.asarray(J, float).reshape(-1, 3)
    n = float(np.linalg.norm(ff))
    if n == 0.0 or J.shape[0] == 0:
        return ff.copy()
    a = ff / n
    P = np.eye(3) - np.outer(a, a)  # the plane normal to the feed-forward
    d = -np.linalg.pinv(J @ P, rcond=1e-9) @ (J @ ff)
    d = P @ d  # exactly normal to ff (pinv's range is, up to rounding)
    limit = np.tan(max_tilt_rad) * n
    nd = float(np.linalg.norm(d))
    if nd > limit:
        d *= limit / nd
    return ff + d
