"""Figures of a servo's time series: overshoot past zero, a path's straightness."""

from __future__ import annotations

import numpy as np

#: overshoot is measured against the initial error, or against this when the initial
#: error is smaller (a feature starting at its goal has no transient to overshoot):
#: 0.5 mm for x_n, y_n, a_n [m], 5 mrad for alpha and the plane tilt t_x, t_y
OVERSHOOT_FLOOR = {"x_n": 5e-4, "y_n": 5e-4, "a_n": 5e-4, "alpha": 5e-3, "t_x": 5e-3, "t_y": 5e-3}


def overshoot(e: np.ndarray, floor: float) -> float:
    """How far a feature error series (k,) crosses past zero, relative to its initial
    error (or ``floor`` when that is smaller): 0 for a monotone decay."""
    e = np.asarray(e, float)
    e0 = float(e[0])
    past = float(np.max(-np.sign(e0) * e)) if e0 != 0 else float(np.max(np.abs(e)))
    return max(0.0, past) / max(abs(e0), floor)


def line_deviation(path: np.ndarray) -> float:
    """Largest distance (path units) of a 2-D path (k, 2) from its start-end segment."""
    path = np.asarray(path, float)
    a, b = path[0], path[-1]
    d = b - a
    n = float(np.linalg.norm(d))
    if n < 1e-12:
        return float(np.max(np.linalg.norm(path - a, axis=1)))
    t = np.clip((path - a) @ d / n**2, 0.0, 1.0)
    return float(np.max(np.linalg.norm(path - (a + t[:, None] * d), axis=1)))


def settle_time(ok: np.ndarray, t: np.ndarray) -> float | None:
    """First time from which the boolean series ``ok`` (k,) stays true (None if never)."""
    ok = np.asarray(ok, bool)
    if not ok.size or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t[0] if bad.size == 0 else t[bad[-1] + 1])
