"""Match: one found instance of a template (its pose, score, contours and region)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qpservo.perception.shape_match.perspective import apply_homography
from qpservo.perception.shape_match.region import Region


@dataclass(frozen=True)
class Match:
    """One match. A template point p_t lands at
    (x, y) + R(axis_angle_deg) diag(scale_x, scale_y) (p_t - ref) [px], R acting on
    (x right, y down) pixel coordinates. For a template whose rotation is observable,
    angle_deg = axis_angle_deg. A circularly symmetric template's rotation is not:
    angle_deg is None, and (axis_angle_deg in (-45, 45], scale_x, scale_y) describe the
    matched ellipse (its axes, scale_x the one nearer to x). score: eq. 2 in [-1, 1]
    (1.0 = perfect). contour: the matched contours (K_i, 2) [px], outer boundaries
    first; region: the same as a Region (the area between them, for exact moments).
    A weakly keyed template (a ring with a hinge or notch) whose key points score below
    ``KEY_SEEN`` in this frame (``key_score``: the key hidden, e.g. under an occluder) has
    angle_deg None too: the pose (axis_angle_deg, contour, region) is then the best guess,
    its angle not seen. homography: the last refinement's (see ``apply``)."""

    x: float
    y: float
    angle_deg: float | None
    scale_x: float
    scale_y: float
    score: float
    contour: tuple[np.ndarray, ...]
    region: Region
    axis_angle_deg: float = 0.0
    homography: np.ndarray | None = None  # (3, 3): template points rel. ref -> image [px]
    key_score: float | None = None  # weakly keyed templates: eq. 2 of the key points alone

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Template points (N, 2) relative to the model's ref [template px] -> image (N, 2)
        [px]: by the homography when the match has one (``perspective=True``), else by
        (x, y) + R(axis_angle_deg) diag(scale_x, scale_y) p."""
        p = np.asarray(points, float).reshape(-1, 2)
        if self.homography is not None:
            return apply_homography(self.homography, p)
        a = np.radians(self.axis_angle_deg)
        r = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        return p @ (r @ np.diag([self.scale_x, self.scale_y])).T + [self.x, self.y]
