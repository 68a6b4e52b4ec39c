"""The peg's yaw relative to a polygonal opening, from the images (``perception.yaw``).

Closed form (a pinhole camera, no renderer): a face parallel to the opening's plane, mapped
into that plane through the opening's homography, is a similarity of the face (a homothety:
angles kept), so its angle there is the relative yaw, with the sign rule of the module for
either orientation of the plane frame. Rendered (MuJoCo): the yaw measured from the tracker's
face fit against the bodies' true yaw, and its change against a known turn of the tool
(finite difference, sign and gain)."""

import math

import numpy as np
import pytest

from qpservo.model.camera import look_at, project
from qpservo.perception.geometry import unit_polygon
from qpservo.perception.yaw import (
    ViewYaw,
    fuse_yaw,
    homography_orientation,
    stereo_yaw,
    symmetry_period_rad,
    view_yaw,
    wrap_period,
)


def test_wrap_and_period():
    assert symmetry_period_rad("cylinder") is None
    assert symmetry_period_rad("square") == pytest.approx(math.pi / 2)
    assert wrap_period(math.radians(50), math.pi / 2) == pytest.approx(math.radians(-40))
    assert wrap_period(math.radians(-31), math.pi / 3) == pytest.approx(math.radians(29))
    assert wrap_period(math.pi / 4, math.pi / 2) == pytest.approx(math.pi / 4)


def test_fuse_is_circular_within_the_period():
    a, b = math.radians(44), math.radians(-44)  # 2 deg apart across the square's wrap
    fused = fuse_yaw({"left": ViewYaw(a, 0, 1), "right": ViewYaw(b, 0, 1)}, "square")
    assert abs(abs(fused) - math.radians(45)) < 1e-9
    assert fuse_yaw({"left": None, "right": None}, "square") is None
    assert fuse_yaw({"left": ViewYaw(a, 0, 1)}, "cylinder") is None


def test_view_yaw_rejects_a_cylinder():
    with pytest.raises(ValueError, match="no yaw"):
        view_yaw(np.zeros(4), np.eye(3), "cylinder")


def _plane_to_image(M: np.ndarray, center, radius: float, yaw: float, mirror: bool):
    """The opening's homography (3, 3): unit n-gon coordinates (the frame
    ``plane_homography`` fits, possibly mirrored by the contour's order) to the image."""
    c, s = math.cos(yaw), math.sin(yaw)
    m = -1.0 if mirror else 1.0
    # plane (x, y) -> world (X, Y, 0): centre + radius R(yaw) diag(1, m) (x, y)
    A = radius * np.array([[c, -s * m], [s, c * m]])
    T = np.array([[A[0, 0], A[0, 1], center[0]], [A[1, 0], A[1, 1], center[1]], [0, 0, 0]])
    W = np.vstack([T[:2], np.zeros(3), [0, 0, 1.0]])  # (4, 3) homogeneous world point
    return M @ W


@pytest.mark.parametrize("n_sides", [4, 6])
@pytest.mark.parametrize("mirror", [False, True])
@pytest.mark.parametrize("eye", [(-0.08, -0.5, 0.45), (0.3, -0.35, 0.3)])
def test_face_above_the_plane_maps_to_a_similarity_with_the_relative_yaw(n_sides, mirror, eye):
    cam = look_at(np.array(eye), np.array([0.0, 0.0, 0.02]), f_px=700)
    hole_yaw, peg_yaw = 0.3, 0.3 + math.radians(2.5)  # the peg 2.5 deg ahead about up
    H = _plane_to_image(cam.M, (0.0, 0.0), 0.02, hole_yaw, mirror)
    unit = unit_polygon(n_sides)
    c, s = math.cos(peg_yaw), math.sin(peg_yaw)
    corners = np.array([[0.004, -0.003, 0.03]]) + np.column_stack(
        [0.0205 * (unit @ np.array([[c, s], [-s, c]])), np.zeros(n_sides)]
    )  # the peg's bottom face, 30 mm above the opening, 4-5 mm off its axis
    img = np.array([project(cam.M, X) for X in corners])
    q = np.c_[img, np.ones(n_sides)] @ np.linalg.inv(H).T
    z = (q[:, 0] + 1j * q[:, 1]) / q[:, 2]
    u = unit[:, 0] + 1j * unit[:, 1]
    if mirror:  # a mirrored frame meets the corners in the opposite order
        u = u[(-np.arange(n_sides)) % n_sides]
    ratio = (z - z.mean()) / u  # a similarity: the same complex factor for every corner
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-9, atol=1e-12)
    psi = float(np.angle(ratio[0]))
    face = np.array([z.mean().real, z.mean().imag, abs(ratio[0]), psi])
    expect = -1 if not mirror else 1  # the plane frame's normal is "up" unless mirrored
    assert homography_orientation(H, face[:2]) == expect
    y = view_yaw(face, H, "square" if n_sides == 4 else "hexagon")
    assert y.yaw_rad == pytest.approx(math.radians(2.5), abs=1e-9)


def test_stereo_yaw_needs_agreeing_views():
    H = _plane_to_image(look_at(np.array([0, -0.5, 0.45]), np.zeros(3)).M, (0, 0), 0.02, 0, False)

    class Plane:
        homography = H

    planes = {"left": Plane(), "right": Plane()}
    f = np.array([0.0, 0.0, 1.0, math.radians(1.0)])  # yaw +1 deg (orientation -1)
    g = np.array([0.0, 0.0, 1.0, math.radians(1.4)])
    assert stereo_yaw({"left": f, "right": g}, planes, "square") == pytest.approx(math.radians(1.2))
    far = np.array([0.0, 0.0, 1.0, math.radians(4.0)])
    assert stereo_yaw({"left": f, "right": far}, planes, "square") is None
    assert stereo_yaw({"left": f, "right": None}, planes, "square") == pytest.approx(
        math.radians(1.0)
    )
    assert stereo_yaw({"left": f, "right": g}, planes, "cylinder") is None


sw = pytest.importorskip("sim.world")


@pytest.mark.parametrize(("pair", "trial"), [("square", 1), ("square", 3), ("hexagon", 2)])
def test_rendered_yaw_against_truth_and_a_known_turn(pair, trial):
    from qpservo.task.spec import Task
    from qpservo.testing.yaw_views import measured_view_yaws, yaw_view

    task = Task.from_yaml(f"tasks/{pair}_tight.yaml")
    got = {}
    for turn_deg in (-1.5, 1.5):
        with sw.open_world(task, seed=trial, trial=trial) as w:
            view = yaw_view(w, pair, turn_rad=math.radians(turn_deg))
        ys = measured_view_yaws(task, view)
        assert all(y is not None for y in ys.values()), ys
        fused = fuse_yaw(ys, pair)
        # against the bodies' true relative yaw (the fixture's yaw jitter included)
        assert abs(math.degrees(fused - view.true_yaw_rad)) < 0.35, (turn_deg, ys)
        got[turn_deg] = fused
    # finite difference: a +3 deg turn of the tool about up reads +3 deg (sign, gain 1)
    assert math.degrees(got[1.5] - got[-1.5]) == pytest.approx(3.0, abs=0.5)
