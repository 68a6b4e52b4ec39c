"""An exact pinhole projector of a planar polygonal target, for checking image-moment
features and their interaction matrices without rasterising anything.

A perspective projection maps straight lines to straight lines, so the image of a 3-D
planar polygon is exactly the polygon of its projected vertices; its moments
(``Moments.from_polygon``) are exact. Poses are 4x4 homogeneous matrices; the camera
frame is OpenCV's (x right, y down, z forward); a twist (6,) = (v [m/s], w [rad/s]) is in
the camera frame and moves the camera (the target is still).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from qpservo.features.moments import Moments


def skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def rotation(axis: Sequence[float], angle_rad: float) -> np.ndarray:
    """Rodrigues rotation (3, 3) about ``axis`` by ``angle_rad``."""
    a = np.asarray(axis, float)
    n = np.linalg.norm(a)
    if n == 0 or angle_rad == 0:
        return np.eye(3)
    K = skew(a / n)
    return np.eye(3) + np.sin(angle_rad) * K + (1 - np.cos(angle_rad)) * K @ K


def se3_exp(twist: np.ndarray) -> np.ndarray:
    """Exponential (4, 4) of a twist (6,) = (v, w): the pose reached moving at ``twist``
    (expressed in the moving frame) for unit time."""
    v, w = np.asarray(twist[:3], float), np.asarray(twist[3:], float)
    th = float(np.linalg.norm(w))
    T = np.eye(4)
    if th < 1e-12:
        T[:3, 3] = v
        return T
    K = skew(w / th)
    T[:3, :3] = np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K
    V = np.eye(3) + (1 - np.cos(th)) / th * K + (th - np.sin(th)) / th * K @ K
    T[:3, 3] = V @ v
    return T


def move_camera(T_wc: np.ndarray, twist: np.ndarray, dt: float) -> np.ndarray:
    """Camera pose (4, 4) after moving at the camera-frame ``twist`` (6,) for ``dt`` [s]."""
    return T_wc @ se3_exp(np.asarray(twist, float) * dt)


@dataclass(frozen=True)
class PlanarTarget:
    """Polygon contours (each (n, 2) [m], holes included) in the plane z = 0 of the
    target frame, posed by ``T_wo`` (4, 4) in the world."""

    contours: tuple[np.ndarray, ...]
    T_wo: np.ndarray

    def points_world(self) -> list[np.ndarray]:
        R, t = self.T_wo[:3, :3], self.T_wo[:3, 3]
        return [np.c_[c, np.zeros(len(c))] @ R.T + t for c in self.contours]

    def image_contours(self, T_wc: np.ndarray) -> list[np.ndarray]:
        """The contours in normalised image coordinates (each (n, 2)) seen from ``T_wc``.
        Raises ValueError if a vertex is not in front of the camera."""
        Rc, tc = T_wc[:3, :3], T_wc[:3, 3]
        out = []
        for P in self.points_world():
            Pc = (P - tc) @ Rc  # = Rc^T (P - tc) per row
            if np.any(Pc[:, 2] <= 1e-9):
                raise ValueError("a target vertex is behind the camera")
            out.append(Pc[:, :2] / Pc[:, 2:3])
        return out

    def moments(self, T_wc: np.ndarray) -> Moments:
        """Exact moments of the target's image (normalised coordinates)."""
        return Moments.from_polygon(self.image_contours(T_wc))

    def plane(self, T_wc: np.ndarray) -> tuple[float, float, float]:
        """(A, B, C) [1/m] of the target plane in the camera frame: 1/Z = A x + B y + C."""
        T_co = np.linalg.inv(T_wc) @ self.T_wo
        n = T_co[:3, 2]  # plane normal in the camera frame
        d = float(n @ T_co[:3, 3])  # n . P = d for points P of the plane
        if abs(d) < 1e-12:
            raise ValueError("the camera centre lies in the target plane")
        A, B, C = n / d
        return float(A), float(B), float(C)

    def depth_at_centre(self, T_wc: np.ndarray) -> float:
        """Depth [m] of the target frame's origin in the camera frame."""
        T_co = np.linalg.inv(T_wc) @ self.T_wo
        return float(T_co[2, 3])


def circle(radius_m: float, n: int = 256, *, centre=(0.0, 0.0), start_rad: float = 0.0):
    """A regular n-gon (n, 2) inscribed in a circle (counter-clockwise)."""
    a = start_rad + 2 * np.pi * np.arange(n) / n
    return np.c_[centre[0] + radius_m * np.cos(a), centre[1] + radius_m * np.sin(a)]


def looking_down(p_eye: np.ndarray, target: np.ndarray, *, yaw_rad: float = 0.0) -> np.ndarray:
    """Camera pose (4, 4) at ``p_eye`` whose optical axis (z) points at ``target``, the
    camera x axis as close to world +x rotated by ``yaw_rad`` about the view axis."""
    z = np.asarray(target, float) - np.asarray(p_eye, float)
    z /= np.linalg.norm(z)
    ref = np.array([np.cos(yaw_rad), np.sin(yaw_rad), 0.0])
    x = ref - z * (ref @ z)
    if np.linalg.norm(x) < 1e-9:
        x = np.array([0.0, 1.0, 0.0]) - z * z[1]
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.c_[x, y, z]
    T[:3, 3] = p_eye
    return T
