"""The two feature kinds share one interface: names, error(), interaction()."""

from __future__ import annotations

import numpy as np
import pytest

from qpservo.features import MomentFeature, Moments, PointFeature, wrap_half_turn
from qpservo.testing.planar_projector import circle, looking_down, move_camera


def _project(T_wc, P):
    Pc = T_wc[:3, :3].T @ (P - T_wc[:3, 3])
    return Pc[:2] / Pc[2], Pc[2]


def test_point_feature_interaction_matches_finite_differences():
    P = np.array([0.03, -0.02, 0.0])
    T_wc = looking_down(np.array([0.0, 0.01, 0.25]), np.array([0.01, 0, 0]), yaw_rad=0.4)
    s, z = _project(T_wc, P)
    f = PointFeature(s, np.zeros(2), z)
    L = f.interaction()
    h = 1e-6
    fd = []
    for k in range(6):
        tw = np.zeros(6)
        tw[k] = 1.0
        fd.append(
            (_project(move_camera(T_wc, tw, h), P)[0] - _project(move_camera(T_wc, tw, -h), P)[0])
            / (2 * h)
        )
    np.testing.assert_allclose(L, np.column_stack(fd), atol=1e-7)
    np.testing.assert_allclose(f.error(), s)
    assert f.names == ("x", "y")


def test_moment_feature_drops_alpha_for_a_ring_and_keeps_it_for_a_keyed_region():
    ring = [circle(0.1, 256), circle(0.07, 256)]
    tab = np.array([[0.101, -0.01], [0.13, -0.01], [0.13, 0.01], [0.101, 0.01]])
    m_ring = Moments.from_polygon(ring)
    m_ring_star = m_ring.translated(0.01, 0.0)
    f = MomentFeature.from_moments(m_ring, m_ring_star, 0.15)
    assert f.names == ("x_n", "y_n", "a_n") and not f.alpha_controlled
    assert f.error().shape == (3,) and f.interaction().shape == (3, 6)
    assert np.all(np.isfinite(f.interaction()))
    keyed = Moments.from_polygon([*ring, tab])
    g = MomentFeature.from_moments(keyed, keyed, 0.15)
    assert g.alpha_controlled and g.names[-1] == "alpha"
    np.testing.assert_allclose(g.error(), 0.0, atol=1e-12)
    assert g.interaction().shape == (4, 6)
    # a keyed desired region but an unkeyed current one (tab lost): alpha not controlled
    assert not MomentFeature.from_moments(m_ring, keyed, 0.15).alpha_controlled


def test_alpha_error_wraps_modulo_half_turn():
    assert wrap_half_turn(np.pi - 0.1) == pytest.approx(-0.1)
    assert wrap_half_turn(-np.pi / 2 - 0.05) == pytest.approx(np.pi / 2 - 0.05)
    with pytest.raises(ValueError, match="interaction_at"):
        m = Moments.from_polygon(circle(0.1, 16))
        MomentFeature.from_moments(m, m, 0.15, interaction_at="nowhere")


def test_plane_feature_interaction_matches_finite_differences():
    from qpservo.features import PlaneFeature
    from qpservo.testing.planar_projector import PlanarTarget, rotation

    T_wo = np.eye(4)
    T_wo[:3, :3] = rotation((0.3, 1, 0), 0.25)
    target = PlanarTarget((circle(0.02, 8),), T_wo)
    T_wc = looking_down(np.array([0.01, -0.02, 0.15]), np.zeros(3), yaw_rad=0.5)
    f = PlaneFeature.from_plane(target.plane(T_wc))
    h = 1e-6
    fd = []
    for k in range(6):
        tw = np.zeros(6)
        tw[k] = 1.0
        sp = PlaneFeature.from_plane(target.plane(move_camera(T_wc, tw, h))).s
        sm = PlaneFeature.from_plane(target.plane(move_camera(T_wc, tw, -h))).s
        fd.append((sp - sm) / (2 * h))
    np.testing.assert_allclose(f.interaction(), np.column_stack(fd), atol=1e-7)
