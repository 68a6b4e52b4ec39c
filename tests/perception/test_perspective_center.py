"""The image of a circle's centre under perspective (the pole of the plane's vanishing line)
and the vanishing line from two concentric circles, against a pinhole camera's closed-form
projection."""

import numpy as np
import pytest

from qpservo.perception.geometry import fit_ellipse, horizon_of_concentric, pole_center
from qpservo.perception.hole import far_arc


def _camera(elevation_deg: float, roll_deg: float = 0.0) -> np.ndarray:
    """A 640x480 pinhole (f = 600 px) 0.5 m from the origin, looking down at it: M (3, 4)."""
    e, r = np.radians(elevation_deg), np.radians(roll_deg)
    pos = 0.5 * np.array([0.0, -np.cos(e), np.sin(e)])
    z = -pos / np.linalg.norm(pos)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    rot = np.array([x, y, z])  # rows: camera axes in the world
    cr, sr = np.cos(r), np.sin(r)
    rot = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]]) @ rot
    k = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
    return k @ np.c_[rot, -rot @ pos]


def _project(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    q = np.c_[pts, np.ones(len(pts))] @ m.T
    return q[:, :2] / q[:, 2:]


def _circle(center, r, n=720):
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.asarray(center) + r * np.c_[np.cos(a), np.sin(a), np.zeros(n)]


def _horizon(m: np.ndarray) -> np.ndarray:
    return np.cross(m[:, 0], m[:, 1])  # vanishing points of x and y span the horizon


@pytest.mark.parametrize("elevation,roll,center", [(50, 0, (0, 0, 0)), (35, 4, (0.03, 0.02, 0.01))])
def test_pole_of_the_horizon_is_the_projected_centre(elevation, roll, center):
    m = _camera(elevation, roll)
    c, q = fit_ellipse(_project(m, _circle(center, 0.0225)))
    true = _project(m, np.array([center], float))[0]
    assert np.hypot(*(c - true)) > 0.2  # the ellipse's centre is biased ...
    assert np.hypot(*(pole_center(c, q, _horizon(m)) - true)) < 0.01  # ... the pole is not


def test_line_at_infinity_gives_the_ellipse_centre():
    c, q = np.array([100.0, 50.0]), np.diag([1 / 30.0**2, 1 / 10.0**2])
    assert np.allclose(pole_center(c, q, np.array([0.0, 0.0, 1.0])), c)


@pytest.mark.parametrize("elevation,roll", [(50, 0), (40, -5)])
def test_horizon_from_the_far_arc_of_a_concentric_circle(elevation, roll):
    m = _camera(elevation, roll)
    inner = _project(m, _circle((0, 0, 0), 0.0225))
    outer = _project(m, _circle((0, 0, 0), 0.0525))
    c, q = fit_ellipse(inner)
    far = outer[outer[:, 1] < c[1]]
    h = horizon_of_concentric(c, q, far)
    assert h is not None
    true = _horizon(m)
    h, true = h / np.linalg.norm(h[:2]), true / np.linalg.norm(true[:2])
    h = h * np.sign(h @ true)
    assert abs(h[:2] @ c + h[2] - (true[:2] @ c + true[2])) < 0.01 * abs(true[:2] @ c + true[2])
    assert np.degrees(np.arccos(np.clip(h[:2] @ true[:2], -1, 1))) < 0.5
    ce = pole_center(c, q, h)
    assert np.hypot(*(ce - _project(m, np.zeros((1, 3)))[0])) < 0.02


def test_far_arc_keeps_the_top_edge_above_the_side_silhouette():
    # a fixture-like outline: the top ellipse's far half, two vertical sides, the foot
    a = np.linspace(np.pi, 2 * np.pi, 200)
    top = np.c_[100 + 50 * np.cos(a), 100 + 20 * np.sin(a)]
    left = np.c_[np.full(30, 50.0), np.linspace(100, 160, 30)]
    foot = np.c_[100 - 50 * np.cos(a), 160 - 20 * np.sin(a)]
    right = np.c_[np.full(30, 150.0), np.linspace(160, 100, 30)]
    outline = np.vstack([top[::-1], left, foot[::-1], right])
    arc = far_arc(outline)
    assert len(arc) > 100 and arc[:, 1].max() < 100 - 2.9


def test_circle_homography_maps_parallel_circles_like_the_camera():
    from qpservo.perception.geometry import (
        apply_homography,
        circle_homography,
        polyline_distance,
    )

    m = _camera(45, 3)
    c, q = fit_ellipse(_project(m, _circle((0.01, 0.0, 0.0), 0.0225)))
    h = circle_homography(c, q, _horizon(m))
    assert np.allclose(
        apply_homography(h, np.zeros((1, 2))), _project(m, [[0.01, 0, 0]]), atol=1e-3
    )
    # a concentric circle twice as large, in plane units, lands on its image
    a = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    mapped = apply_homography(h, 2 * np.c_[np.cos(a), np.sin(a)])
    ring = _project(m, _circle((0.01, 0.0, 0.0), 0.045, n=4000))
    assert polyline_distance(mapped, np.vstack([ring, ring[:1]])).max() < 0.01
