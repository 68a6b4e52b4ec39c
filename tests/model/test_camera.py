"""Camera model against independent computations (finite differences, closed forms)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qpservo.model import camera


def random_camera(rng):
    eye = rng.uniform(-1, 1, size=3) + np.array([0.0, 0.0, 1.5])
    tgt = rng.uniform(-0.1, 0.1, size=3)
    cam = camera.look_at(eye, tgt, f_px=rng.uniform(400, 1200))
    return cam, tgt


@pytest.mark.parametrize("seed", range(20))
def test_interaction_matches_finite_difference(seed):
    rng = np.random.default_rng(seed)
    cam, tgt = random_camera(rng)
    M = cam.M * rng.uniform(0.1, 10)  # any scale: z * dy/dt = D(y) dp/dt holds with M's z
    p = tgt + rng.normal(scale=0.05, size=3)
    v = rng.normal(size=3)
    eps = 1e-6
    ydot_fd = (camera.project(M, p + eps * v) - camera.project(M, p - eps * v)) / (2 * eps)
    y = camera.project(M, p)
    z = camera.depth(M, p)
    np.testing.assert_allclose(z * ydot_fd, camera.interaction(M, y) @ v, rtol=1e-6, atol=1e-6)


def test_normalised_depth_is_metric():
    rng = np.random.default_rng(3)
    cam, tgt = random_camera(rng)
    p = tgt + np.array([0.01, -0.02, 0.03])
    Mn = camera.normalise(7.5 * cam.M)
    dist_along_axis = (cam.R @ p + cam.t)[2]
    assert camera.depth(Mn, p) == pytest.approx(dist_along_axis, rel=1e-12)


def test_relative_error_is_scale_invariant_and_triangulation_exact():
    rng = np.random.default_rng(4)
    cams = {}
    for s, x in (("left", 0.2), ("right", -0.2)):
        cams[s] = camera.look_at(np.array([-0.8, x, 0.6]), np.zeros(3)).M
    assert camera.relative_error(-3.0 * cams["left"], cams["left"]) < 1e-12
    p = rng.normal(scale=0.05, size=3)
    ys = {s: camera.project(M, p) for s, M in cams.items()}
    np.testing.assert_allclose(camera.triangulate(cams, ys), p, atol=1e-9)


def test_triangulation_minimises_the_pixel_error_of_an_inconsistent_target():
    """Two cameras at 0.4 m and 1.6 m, a target 1 px off any point's images: the
    triangulated point is where the pixel reprojection error's finite-difference gradient
    vanishes (an independent check of the Gauss-Newton step), and its error is below the
    DLT's (``iterations=0``), which weights the views by depth and splits the residual
    differently."""
    cams = {
        "left": camera.look_at(np.array([-0.4, 0.05, 0.1]), np.zeros(3)).M,
        "right": camera.look_at(np.array([0.3, -1.5, 0.5]), np.zeros(3)).M,
    }
    p = np.array([0.01, -0.02, 0.015])
    ys = {s: camera.project(M, p) for s, M in cams.items()}
    ys["left"] = ys["left"] + np.array([0.0, 1.0])

    def err(x: np.ndarray) -> float:
        return sum(float(np.sum((ys[s] - camera.project(M, x)) ** 2)) for s, M in cams.items())

    x = camera.triangulate(cams, ys, iterations=3)
    h = 1e-7
    grad = [(err(x + e) - err(x - e)) / (2 * h) for e in np.eye(3) * h]
    dlt = camera.triangulate(cams, ys, iterations=0)
    grad_dlt = [(err(dlt + e) - err(dlt - e)) / (2 * h) for e in np.eye(3) * h]
    assert np.abs(grad).max() < 0.01 < 100.0 < np.abs(grad_dlt).max()
    assert err(x) < 0.5 * err(dlt)  # 0.057 against 0.230 px^2
    np.testing.assert_allclose(camera.triangulate(cams, ys), x, atol=1e-6)  # one step


def test_perturbed_nominal_camera_has_requested_errors():
    cam = camera.look_at(np.array([-1.0, 0.2, 0.5]), np.zeros(3), f_px=700)
    nom = camera.perturbed(cam, seed=1, focal_error=0.3, rotation_deg=15, translation_m=0.1)
    assert abs(nom.K[0, 0] / cam.K[0, 0] - 1) == pytest.approx(0.3)
    angle = np.degrees(np.arccos((np.trace(nom.R @ cam.R.T) - 1) / 2))
    assert angle == pytest.approx(15.0, abs=1e-6)
    assert np.linalg.norm(nom.center - cam.center) == pytest.approx(0.1)


def test_behind_camera_is_an_error():
    cam = camera.look_at(np.array([1.0, 0.0, 0.0]), np.zeros(3))
    with pytest.raises(ValueError, match="behind"):
        camera.project(cam.M, np.array([2.0, 0.0, 0.0]))


_f = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(
    eye=st.tuples(_f, _f, st.floats(0.8, 2.0)),
    off=st.tuples(_f, _f, _f),
    v=st.tuples(_f, _f, _f),
    f_px=st.floats(200, 2000),
    scale=st.floats(0.01, 100),
)
def test_interaction_property(eye, off, v, f_px, scale):
    """z dy/dt == D(y) dp/dt for any camera, point in front of it, velocity and scale of M."""
    if np.hypot(eye[0], eye[1]) < 0.05:
        return  # looking straight down: look_at asks for another 'up' (tested elsewhere)
    cam = camera.look_at(np.array(eye), np.zeros(3), f_px=f_px)
    M = scale * cam.M
    p = 0.1 * np.array(off)
    if camera.depth(M, p) < 0.2 * scale:
        return
    v = np.array(v)
    eps = 1e-6
    fd = (camera.project(M, p + eps * v) - camera.project(M, p - eps * v)) / (2 * eps)
    D = camera.interaction(M, camera.project(M, p))
    np.testing.assert_allclose(camera.depth(M, p) * fd, D @ v, rtol=1e-5, atol=1e-4 * scale * f_px)
