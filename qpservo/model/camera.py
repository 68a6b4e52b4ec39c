"""Pinhole camera model in projection-matrix form, and the depth-independent interaction.

A camera is a 3x4 projection matrix ``M = K [R | t]`` (rows ``m1, m2, m3``, left 3x3 block
``P``). A base-frame point ``p`` (3,) projects to ``y = M [p; 1] / z`` with depth
``z = m3 . [p; 1] > 0``. Its image velocity obeys ``z [du, dv] = D(y) dp`` with the
depth-independent interaction matrix ``D(y) = P[:2] - y[:, None] p3^T`` (2, 3), which is
linear in ``M`` for a measured ``y`` (seed paper eqs. 12-15).

``M`` is only defined up to scale; :func:`normalise` fixes ``||p3|| = 1`` and a positive
depth, so that ``z`` is the metric depth when ``M = K [R | t]`` with ``K[2] = [0, 0, 1]``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.linalg import rq

from qpservo.errors import QPServoError
from relations.names import VIEWS

SIDES = VIEWS  # the views, in the relations' column order


def homogeneous(p: np.ndarray) -> np.ndarray:
    """``[p; 1]`` (4,) of a point (3,)."""
    return np.append(np.asarray(p, dtype=float), 1.0)


def depth(M: np.ndarray, p: np.ndarray) -> float:
    """Depth ``z = m3 . [p; 1]`` of the point ``p`` (3,) [m when ``||p3|| = 1``]."""
    return float(M[2, :3] @ p + M[2, 3])


class BehindCamera(QPServoError, ValueError):
    """A point projected through a matrix that has it behind the camera (with an estimated
    matrix: the estimate no longer describes the camera)."""


def project(M: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Pixel coordinates ``[u, v]`` (2,) of the base-frame point ``p`` (3,) [px]; raises
    :class:`BehindCamera` when ``p`` is not in front of the camera."""
    h = M[:, :3] @ p + M[:, 3]
    if h[2] <= 0.0:
        raise BehindCamera(f"point {p} is behind the camera (depth {h[2]:.3g} <= 0)")
    return h[:2] / h[2]


def interaction(M: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Depth-independent interaction ``D(y) = P[:2] - y p3^T`` (2, 3) at the pixel ``y`` (2,).

    ``z * dy/dt = D(y) @ dp/dt`` for a point moving with velocity ``dp/dt`` (3,).
    """
    return M[:2, :3] - np.outer(y[:2], M[2, :3])


def image_jacobian(M: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Classical point image Jacobian ``dy/dp = D(y(p)) / z(p)`` (2, 3) [px/m]."""
    return interaction(M, project(M, p)) / depth(M, p)


def normalise(M: np.ndarray) -> np.ndarray:
    """``M`` scaled so that ``||p3|| = 1`` (a new array). The sign is kept."""
    n = float(np.linalg.norm(M[2, :3]))
    if not np.isfinite(n) or n <= 0.0:
        raise ValueError("projection matrix has a zero third row; cannot normalise its scale")
    return M / n


def relative_error(M_hat: np.ndarray, M: np.ndarray) -> float:
    """Relative Frobenius error of ``M_hat`` against ``M`` up to scale and sign:
    ``min_s ||s M_hat - M|| / ||M||`` (scale-invariant, 0 when equal up to scale)."""
    a = M_hat.ravel()
    b = M.ravel()
    s = float(a @ b) / float(a @ a)
    return float(np.linalg.norm(s * a - b) / np.linalg.norm(b))


def triangulate(
    Ms: Mapping[str, np.ndarray], ys: Mapping[str, np.ndarray], *, iterations: int = 1
) -> np.ndarray:
    """The base-frame point (3,) that best explains ``ys[side]`` (2,) [px] seen through
    ``Ms[side]`` (3, 4), two or more views: the one with the least squared pixel
    reprojection error, by ``iterations`` Gauss-Newton steps from the linear (DLT)
    solution (0: the DLT alone; one step is within 1e-8 m of the minimum for the bench's
    cylinder trial 3 target, 5e-7 m for views at 0.4 and 1.6 m in the tests).

    The DLT's algebraic error weights each view by the point's depth in it; for a target
    no point reaches exactly (a per-view offset), that weighting decides how the residual
    is split between the views, and an estimated matrix's depth is not the true one: the
    split then differs from the true cameras' by ~0.4 px per view (measured, cylinder
    trial 3, docs/precision.md). The pixel error does not depend on it."""
    M = np.stack([normalise(np.asarray(m, float)) for m in Ms.values()])  # (V, 3, 4)
    y = np.stack([np.asarray(ys[side][:2], float) for side in Ms])  # (V, 2)
    A = (M[:, :2, :] - y[:, :, None] * M[:, None, 2, :]).reshape(-1, 4)  # DLT rows
    X = np.linalg.solve(A[:, :3].T @ A[:, :3], -A[:, :3].T @ A[:, 3])
    for _ in range(iterations):
        h = M[:, :, :3] @ X + M[:, :, 3]  # (V, 3)
        if np.any(h[:, 2] <= 0.0):
            return X  # behind a camera: the caller's projection raises
        uv = h[:, :2] / h[:, 2:]
        J = ((M[:, :2, :3] - uv[:, :, None] * M[:, None, 2, :3]) / h[:, 2, None, None]).reshape(
            -1, 3
        )
        X = X + np.linalg.solve(J.T @ J, J.T @ (y - uv).ravel())
    return X


# --------------------------------------------------------------------------- building cameras


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics ``K`` (3, 3) and the base-to-camera pose ``R`` (3, 3), ``t`` (3,) [m]
    (a base point ``p`` is at ``R p + t`` in the camera frame)."""

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int = 640
    height: int = 480

    @property
    def M(self) -> np.ndarray:
        """Projection matrix ``K [R | t]`` (3, 4), already with ``||p3|| = 1``."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    @property
    def center(self) -> np.ndarray:
        """Camera centre in the base frame (3,) [m]."""
        return -self.R.T @ self.t


def intrinsics(f_px: float, width: int, height: int) -> np.ndarray:
    """Square-pixel intrinsics with the principal point at the image centre (3, 3)."""
    return np.array([[f_px, 0.0, width / 2.0], [0.0, f_px, height / 2.0], [0.0, 0.0, 1.0]])


def look_at(
    eye: np.ndarray,
    target: np.ndarray,
    *,
    up: tuple[float, float, float] = (0.0, 0.0, 1.0),
    f_px: float = 600.0,
    width: int = 640,
    height: int = 480,
) -> PinholeCamera:
    """A camera at ``eye`` (3,) looking at ``target`` (3,) with image ``v`` pointing
    roughly against ``up`` (so the world's up is the image's up)."""
    eye = np.asarray(eye, float)
    zc = np.asarray(target, float) - eye
    zc /= np.linalg.norm(zc)
    xc = np.cross(zc, np.asarray(up, float))
    if np.linalg.norm(xc) < 1e-9:
        raise ValueError("look_at: viewing direction is parallel to 'up'; pick another up")
    xc /= np.linalg.norm(xc)
    yc = np.cross(zc, xc)
    R = np.vstack([xc, yc, zc])
    return PinholeCamera(intrinsics(f_px, width, height), R, -R @ eye, width, height)


def rotation_about(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rodrigues rotation (3, 3) about the unit ``axis`` (3,)."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle_rad) * Kx + (1 - np.cos(angle_rad)) * Kx @ Kx


def perturbed(
    cam: PinholeCamera,
    *,
    seed: int,
    focal_error: float = 0.30,
    rotation_deg: float = 15.0,
    translation_m: float = 0.10,
) -> PinholeCamera:
    """A rough "nominal" guess of ``cam``: focal length off by ``focal_error`` (relative,
    random sign), the orientation off by ``rotation_deg`` about a random axis and the
    position off by ``translation_m`` in a random direction. Seeded."""
    rng = np.random.default_rng(seed)
    sign = 1.0 if rng.random() < 0.5 else -1.0
    K = cam.K.copy()
    K[0, 0] *= 1.0 + sign * focal_error
    K[1, 1] *= 1.0 + sign * focal_error
    axis = rng.normal(size=3)
    dR = rotation_about(axis, np.deg2rad(rotation_deg))
    R = dR @ cam.R
    d = rng.normal(size=3)
    center = cam.center + translation_m * d / np.linalg.norm(d)
    return PinholeCamera(K, R, -R @ center, cam.width, cam.height)


def camera_from_matrix(M: np.ndarray, width: int, height: int) -> PinholeCamera:
    """Decompose ``M = K [R | t]`` (3, 4) by RQ into a :class:`PinholeCamera`."""
    K, R = rq(M[:, :3])
    S = np.diag(np.sign(np.diag(K)))  # positive focal lengths
    K, R = K @ S, S @ R
    t = np.linalg.solve(K, M[:, 3])
    if np.linalg.det(R) < 0:
        R, t = -R, -t
    scale = K[2, 2]
    return PinholeCamera(K / scale, R, t, width, height)
