"""From a segmented RGB-D frame to the eye-in-hand servo's measurement.

``observe_region(mask, depth, K)``: the region's moments in normalised image coordinates
(``Moments.from_mask`` through ``K``), its four extreme points (kept in view by the QP),
and the target plane ``1/Z = A x + B y + C`` fitted to the depth image over the region
(linear least squares in 1/Z, one pass of outlier rejection), which gives the plane's
tilt for (w_x, w_y).
"""

from __future__ import annotations

import numpy as np

from qpservo.control.eye_in_hand import RegionObservation, extreme_points
from qpservo.features import Moments


def normalised(uv: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixels (k, 2) to normalised image coordinates (k, 2) through K (3, 3)."""
    uv = np.asarray(uv, float)
    p = np.linalg.solve(K, np.vstack([uv.T, np.ones(len(uv))]))
    return (p[:2] / p[2]).T


def fit_plane(mask: np.ndarray, depth: np.ndarray, K: np.ndarray) -> tuple[float, float, float]:
    """(A, B, C) [1/m] of ``1/Z = A x + B y + C`` over the mask's pixels with a valid depth."""
    rows, cols = np.nonzero(mask & np.isfinite(depth) & (depth > 0))
    if rows.size < 10:
        raise ValueError(f"too few depth pixels on the region ({rows.size}) to fit its plane")
    xy = normalised(np.c_[cols, rows], K)
    M = np.c_[xy, np.ones(len(xy))]
    y = 1.0 / depth[rows, cols]
    p = np.linalg.lstsq(M, y, rcond=None)[0]
    r = np.abs(M @ p - y)
    keep = r <= 3.0 * max(np.median(r) * 1.4826, 1e-9)
    if keep.sum() >= 10 and not keep.all():
        p = np.linalg.lstsq(M[keep], y[keep], rcond=None)[0]
    return float(p[0]), float(p[1]), float(p[2])


def observe_region(mask: np.ndarray, depth: np.ndarray | None, K: np.ndarray) -> RegionObservation:
    """The servo's measurement of one frame: ``mask`` (H, W) region O (bool, or soft
    weights in [0, 1]), ``depth`` (H, W) [m] or None (then the plane is taken parallel to
    the image)."""
    K = np.asarray(K, float)
    m = Moments.from_mask(mask, K)
    hard = mask if mask.dtype == bool else np.asarray(mask) >= 0.5
    rows, cols = np.nonzero(hard)
    pts = extreme_points(np.c_[cols, rows].astype(float))
    plane = None if depth is None else fit_plane(hard, depth, K)
    return RegionObservation(m, normalised(pts, K), plane)
