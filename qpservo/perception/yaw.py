"""The peg's yaw relative to a polygonal opening, from the images, calibration-free.

The opening's plane homography (``hole.plane_homography``: the regular n-gon of the hole's
top plane, in units of its circumradius, to the image) is fitted to the rim with the hole's
edges at angle 0. The peg's bottom face is parallel to that plane (the orientation is held
from the grasp), and the central projection that maps a plane parallel to the opening's
onto it through the camera centre is a homothety: it scales and shifts, it keeps angles.
So the bottom face mapped through the opening's homography is ``c + sigma R(psi) n-gon``
(the face fit ``peg_polygon.fit_polygon_projective`` solves exactly this), and ``psi`` is
the peg's yaw relative to the opening, in each view, without any camera parameter. It is
defined modulo the polygon's symmetry (90 deg for a square, 60 deg for a hexagon) and is
wrapped into ``(-180/n, 180/n]`` deg.

Its sign: ``psi`` turns the plane's ``x`` axis toward its ``y`` axis, a rotation about
``x x y``. Where the homography keeps the image's orientation (its Jacobian's determinant
is positive), ``x x y`` is the camera's viewing direction, away from the camera; the yaw
about the axis pointing out of the opening toward the cameras ("up") is then ``-psi``,
else ``+psi``. Both views see the opening from above, so each view's yaw about "up" is
the same quantity; :func:`fuse_yaw` averages them (circularly, within the period).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

#: polygonal shapes and their number of sides (a cylinder has no yaw)
N_SIDES = {"square": 4, "hexagon": 6}


@dataclass(frozen=True)
class ViewYaw:
    """One view's relative yaw: ``yaw_rad`` about "up" (toward the cameras), wrapped into
    the symmetry period; ``psi_rad`` the face fit's raw angle in the opening's plane
    frame; ``orientation`` +1 when the homography keeps the image's orientation, else -1."""

    yaw_rad: float
    psi_rad: float
    orientation: int


def symmetry_period_rad(shape: str) -> float | None:
    """The yaw period of a peg shape [rad] (``pi/2`` square, ``pi/3`` hexagon); None for a
    shape without yaw (cylinder)."""
    n = N_SIDES.get(shape)
    return None if n is None else 2.0 * math.pi / n


def wrap_period(angle_rad: float, period_rad: float) -> float:
    """``angle_rad`` wrapped into ``(-period/2, period/2]`` [rad]."""
    half = 0.5 * period_rad
    a = math.fmod(angle_rad + half, period_rad)
    if a <= 0.0:
        a += period_rad
    return a - half


def homography_orientation(homography: np.ndarray, at: np.ndarray) -> int:
    """+1 when the plane-to-image ``homography`` (3, 3) keeps orientation at the plane point
    ``at`` (2,), -1 when it mirrors it (the sign of its Jacobian's determinant there)."""
    h = np.asarray(homography, float)
    x = np.array([at[0], at[1], 1.0])
    w = h[2] @ x
    uv = (h[:2] @ x) / w
    jac = (h[:2, :2] - np.outer(uv, h[2, :2])) / w  # d(u, v) / d(x, y), (2, 2)
    d = float(np.linalg.det(jac))
    if not math.isfinite(d) or d == 0.0:
        raise ValueError("degenerate opening homography: its Jacobian is singular")
    return 1 if d > 0 else -1


def view_yaw(face: np.ndarray, homography: np.ndarray, shape: str) -> ViewYaw:
    """One view's relative yaw from the bottom-face fit ``face`` (4,) = ``(cx, cy, sigma,
    psi)`` in the opening's plane frame of ``homography`` (3, 3) (plane to image); raises
    ValueError for a shape without yaw."""
    period = symmetry_period_rad(shape)
    if period is None:
        raise ValueError(f"a {shape!r} peg has no yaw to measure (square or hexagon only)")
    face = np.asarray(face, float)
    if face.shape != (4,):
        raise ValueError(f"face must be (cx, cy, sigma, psi), got shape {face.shape}")
    sign = homography_orientation(homography, face[:2])
    psi = float(face[3])
    return ViewYaw(wrap_period(-sign * psi, period), psi, sign)


def fuse_yaw(yaws: Mapping[str, ViewYaw | None], shape: str) -> float | None:
    """The views' yaw about "up" [rad], averaged on the circle of the symmetry period
    (None when no view measured it)."""
    period = symmetry_period_rad(shape)
    vals = [y.yaw_rad for y in yaws.values() if y is not None]
    if period is None or not vals:
        return None
    k = 2.0 * math.pi / period
    c = sum(math.cos(k * a) for a in vals)
    s = sum(math.sin(k * a) for a in vals)
    return wrap_period(math.atan2(s, c) / k, period)


#: the two views' yaws must agree this well to be servoed [rad] (a bad face fit in one)
VIEWS_AGREE_RAD = math.radians(2.0)


def stereo_yaw(
    faces: Mapping[str, np.ndarray | None],
    planes: Mapping[str, object | None],
    shape: str,
    *,
    agree_rad: float = VIEWS_AGREE_RAD,
) -> float | None:
    """The peg's yaw relative to the opening about "up" [rad], fused over the views:
    ``faces`` {view: the frame's bottom-face fit (4,) or None}, ``planes`` {view:
    ``hole.HolePlane`` or None}. None for a shape without yaw, when no view has both a face
    fit and the opening's homography, or when two views disagree by more than
    ``agree_rad``."""
    if symmetry_period_rad(shape) is None:
        return None
    yaws: dict[str, ViewYaw | None] = {}
    for v, face in faces.items():
        h = getattr(planes.get(v), "homography", None)
        yaws[v] = None if face is None or h is None else view_yaw(face, h, shape)
    vals = [y.yaw_rad for y in yaws.values() if y is not None]
    period = symmetry_period_rad(shape)
    assert period is not None
    if len(vals) == 2 and abs(wrap_period(vals[0] - vals[1], period)) > agree_rad:
        return None
    return fuse_yaw(yaws, shape)
