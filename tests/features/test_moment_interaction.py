"""moment_interaction against finite differences of an exact planar projector."""

from __future__ import annotations

import numpy as np
import pytest

from qpservo.features import MomentFeatures, Moments, moment_interaction
from qpservo.features.moment_features import raw_interaction
from qpservo.testing.planar_projector import (
    PlanarTarget,
    circle,
    looking_down,
    move_camera,
    rotation,
)


def _keyed_target(T_wo: np.ndarray) -> PlanarTarget:
    """An irregular pentagon with a square hole: every moment generic, alpha defined."""
    outer = np.array([[0.03, 0.0], [0.012, 0.025], [-0.02, 0.018], [-0.026, -0.012], [0.0, -0.03]])
    hole = np.array([[-0.004, -0.004], [0.006, -0.004], [0.006, 0.005], [-0.004, 0.005]])
    return PlanarTarget((outer, hole), T_wo)


def _features(target, T_wc, a_star, z_star):
    return MomentFeatures.from_moments(target.moments(T_wc), a_star, z_star).s


def _fd(target, T_wc, a_star, z_star, h=1e-6):
    cols = []
    for k in range(6):
        tw = np.zeros(6)
        tw[k] = 1.0
        sp = _features(target, move_camera(T_wc, tw, h), a_star, z_star)
        sm = _features(target, move_camera(T_wc, tw, -h), a_star, z_star)
        cols.append((sp - sm) / (2 * h))
    return np.column_stack(cols)


def _poses():
    """(camera pose, target pose) pairs: parallel planes and tilted ones, off-centre."""
    out = []
    rng = np.random.default_rng(3)
    for k in range(6):
        tilt = 0.0 if k < 2 else np.deg2rad(rng.uniform(8, 35))
        T_wo = np.eye(4)
        T_wo[:3, :3] = rotation(rng.normal(size=3), tilt) @ rotation((0, 0, 1), rng.uniform(-3, 3))
        T_wo[:3, 3] = rng.normal(scale=0.02, size=3)
        eye = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), 0.0])
        z = rng.uniform(0.12, 0.3)
        # camera looking along -z of the world onto the target (plane parallel when tilt=0)
        T_wc = np.eye(4)
        T_wc[:3, :3] = rotation((1, 0, 0), np.pi) @ rotation((0, 0, 1), rng.uniform(-3, 3))
        T_wc[:3, 3] = eye + np.array([0, 0, z]) + T_wo[:3, 3] * [1, 1, 0]
        if k == 5:  # a general pose: optical axis not along the plane normal
            T_wc = looking_down(T_wc[:3, 3], T_wo[:3, 3] + [0.02, -0.01, 0.0], yaw_rad=0.7)
        out.append(pytest.param(T_wc, T_wo, id=f"{'parallel' if tilt == 0 else 'tilted'}-{k}"))
    return out


@pytest.mark.parametrize(("T_wc", "T_wo"), _poses())
def test_interaction_matches_finite_differences(T_wc, T_wo):
    target = _keyed_target(T_wo)
    m = target.moments(T_wc)
    a_star, z_star = 0.8 * m.m00, 0.15
    L = moment_interaction(m, a_star, z_star, plane=target.plane(T_wc))
    L_fd = _fd(target, T_wc, a_star, z_star)
    assert L.shape == (4, 6)
    np.testing.assert_allclose(L, L_fd, atol=1e-6, rtol=0)


def test_raw_moment_rows_match_finite_differences():
    T_wo = np.eye(4)
    T_wo[:3, :3] = rotation((1, 0.3, 0), 0.4)
    T_wc = looking_down(np.array([0.02, -0.01, 0.2]), np.zeros(3), yaw_rad=0.3)
    target = _keyed_target(T_wo)
    m = target.moments(T_wc)
    plane = target.plane(T_wc)
    for i, j in ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2)):
        row = raw_interaction(m, i, j, plane)
        fd = []
        for k in range(6):
            tw = np.zeros(6)
            tw[k] = 1e-6
            mp = target.moments(move_camera(T_wc, tw, 1.0)).m(i, j)
            mm = target.moments(move_camera(T_wc, tw, -1.0)).m(i, j)
            fd.append((mp - mm) / 2e-6)
        np.testing.assert_allclose(row, fd, atol=1e-9)


def test_parallel_plane_block_is_the_closed_form():
    """Plane parallel to the image: the (v_x, v_y, v_z, w_z) block is
    [[-1,0,0,y_n],[0,-1,0,-x_n],[0,0,-1,0],[0,0,0,-1]]."""
    T_wo = np.eye(4)
    T_wc = np.eye(4)
    T_wc[:3, :3] = rotation((1, 0, 0), np.pi) @ rotation((0, 0, 1), 0.3)
    T_wc[:3, 3] = [0.015, -0.02, 0.17]
    target = _keyed_target(T_wo)
    m = target.moments(T_wc)
    z_star = 0.15
    a_star = m.m00 * (0.17 / z_star) ** 2  # a_n = Z exactly
    f = MomentFeatures.from_moments(m, a_star, z_star)
    assert f.s[2] == pytest.approx(0.17, rel=1e-12)
    L = moment_interaction(m, a_star, z_star, plane=target.plane(T_wc))
    xn, yn = f.s[:2]
    block = L[:, [0, 1, 2, 5]]
    want = np.array([[-1, 0, 0, yn], [0, -1, 0, -xn], [0, 0, -1, 0], [0, 0, 0, -1]])
    np.testing.assert_allclose(block, want, atol=1e-9)
    # the default plane (parallel at the depth a_n implies) gives the same matrix
    np.testing.assert_allclose(moment_interaction(m, a_star, z_star), L, atol=1e-9)


def test_alpha_row_undefined_for_a_ring():
    ring = Moments.from_polygon([circle(0.1, 64), circle(0.07, 64)])
    L = moment_interaction(ring, ring.m00, 0.15)
    assert np.all(np.isnan(L[3])) and np.all(np.isfinite(L[:3]))


def test_bad_plane_and_desired_values_are_clear_errors():
    ring = Moments.from_polygon([circle(0.1, 64), circle(0.07, 64)])
    with pytest.raises(ValueError, match="plane must be 3 finite"):
        moment_interaction(ring, ring.m00, 0.15, plane=(0.0, np.nan, 1.0))
    with pytest.raises(ValueError, match="must be positive"):
        MomentFeatures.from_moments(ring, -1.0, 0.15)
