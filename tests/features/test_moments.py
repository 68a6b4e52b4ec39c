"""Moments from polygons (Green's theorem) and masks, against closed forms and cv2."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from qpservo.features import (
    MomentFeatures,
    Moments,
    RegionError,
    alpha_observable,
    anisotropy,
)
from qpservo.testing.planar_projector import circle


def _ring_mask(cx, cy, r_out, r_in, size=(480, 640)):
    v, u = np.mgrid[: size[0], : size[1]].astype(float)
    d2 = (u - cx) ** 2 + (v - cy) ** 2
    return (d2 <= r_out**2) & (d2 >= r_in**2)


def test_rectangle_closed_form_and_orientation_independence():
    w, h, x0, y0 = 3.0, 2.0, 1.5, -0.5
    xy = np.array([[x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0, y0 + h]])
    for poly in (xy, xy[::-1], np.roll(xy, 2, axis=0)):
        m = Moments.from_polygon(poly)
        assert m.m00 == pytest.approx(w * h)
        assert (m.xg, m.yg) == pytest.approx((x0 + w / 2, y0 + h / 2))
        assert m.mu20 == pytest.approx(h * w**3 / 12)
        assert m.mu02 == pytest.approx(w * h**3 / 12)
        assert m.mu11 == pytest.approx(0.0, abs=1e-12)
        assert m.mu(3, 0) == pytest.approx(0.0, abs=1e-10)
        assert m.m(3, 0) == pytest.approx(h * ((x0 + w) ** 4 - x0**4) / 4)
        assert m.m(1, 2) == pytest.approx(((x0 + w) ** 2 - x0**2) / 2 * ((y0 + h) ** 3 - y0**3) / 3)


def test_holes_either_orientation_and_any_order():
    outer, inner = circle(2.0, 400), circle(1.0, 400, centre=(0.3, 0.1))
    ref = Moments.from_polygon(outer).m00 - Moments.from_polygon(inner).m00
    for contours in ([outer, inner], [outer, inner[::-1]], [inner, outer[::-1]]):
        m = Moments.from_polygon(contours)
        assert m.m00 == pytest.approx(ref, rel=1e-12)
    m = Moments.from_polygon([outer, inner])
    # centroid of disc minus disc
    a1, a2 = Moments.from_polygon(outer).m00, Moments.from_polygon(inner).m00
    assert m.xg == pytest.approx((0 - 0.3 * a2) / (a1 - a2))


def test_central_moments_of_third_order_match_direct_sums():
    rng = np.random.default_rng(0)
    mask = rng.random((40, 50)) > 0.6
    m = Moments.from_mask(mask)
    v, u = np.nonzero(mask)
    for i, j in ((3, 0), (2, 1), (1, 2), (0, 3), (2, 0), (1, 1)):
        want = np.sum((u - u.mean()) ** i * (v - v.mean()) ** j)
        assert m.mu(i, j) == pytest.approx(want, rel=1e-9, abs=1e-6)


def test_mask_moments_equal_cv2_moments():
    mask = _ring_mask(301.3, 222.7, 80, 50)
    m = Moments.from_mask(mask)
    c = cv2.moments(mask.astype(np.uint8), binaryImage=True)
    for key in ("m00", "m10", "m01", "m20", "m11", "m02", "mu20", "mu11", "mu02"):
        assert getattr(m, key) == pytest.approx(c[key], rel=1e-9, abs=1e-6), key
    for i, j in ((3, 0), (2, 1), (1, 2), (0, 3)):
        assert m.m(i, j) == pytest.approx(c[f"m{i}{j}"], rel=1e-9)
        assert m.mu(i, j) == pytest.approx(c[f"mu{i}{j}"], rel=1e-6, abs=1e-3)


@pytest.mark.parametrize("radius", [50.0, 80.0, 120.0])
def test_subpixel_contour_matches_mask_on_rings(radius):
    """The exact sub-pixel contour and the pixel mask agree: centroid within 0.05 px,
    area within 0.2 % (rings of outer radius >= 50 px, random sub-pixel centres)."""
    rng = np.random.default_rng(int(radius))
    for _ in range(5):
        cx, cy = 320 + rng.uniform(-40, 40), 240 + rng.uniform(-40, 40)
        r_in = 0.7 * radius
        poly = Moments.from_polygon(
            [circle(radius, 2048, centre=(cx, cy)), circle(r_in, 2048, centre=(cx, cy))]
        )
        mask = Moments.from_mask(_ring_mask(cx, cy, radius, r_in))
        assert poly.m00 == pytest.approx(np.pi * (radius**2 - r_in**2), rel=1e-5)
        assert abs(mask.m00 / poly.m00 - 1) < 2e-3
        assert np.hypot(mask.xg - poly.xg, mask.yg - poly.yg) < 0.05


def test_rasterised_polygon_biases_area_but_the_contour_does_not():
    """cv2.fillPoly of a ~45 000 px^2 square covers about 1 % more than the polygon."""
    xy = np.array([[100.3, 50.6], [312.4, 50.6], [312.4, 262.7], [100.3, 262.7]])
    exact = Moments.from_polygon(xy).m00
    img = np.zeros((480, 640), np.uint8)
    cv2.fillPoly(img, [np.round(xy).astype(np.int32)], 1)
    raster = Moments.from_mask(img).m00
    assert 0.005 < raster / exact - 1 < 0.02
    assert exact == pytest.approx(212.1 * 212.1)


def test_mask_in_normalised_coordinates_through_K():
    K = np.array([[600.0, 0, 319.5], [0, 610.0, 239.5], [0, 0, 1]])
    mask = _ring_mask(350.2, 200.9, 90, 60)
    m_px, m_n = Moments.from_mask(mask), Moments.from_mask(mask, K)
    assert m_n.m00 == pytest.approx(m_px.m00 / (600 * 610))
    assert m_n.xg == pytest.approx((m_px.xg - 319.5) / 600)
    assert m_n.yg == pytest.approx((m_px.yg - 239.5) / 610)
    assert m_n.mu20 == pytest.approx(m_px.mu20 / 600**3 / 610)


@pytest.mark.parametrize("n", [3, 4, 5, 6, 8, 64])
def test_regular_polygons_and_rings_have_no_orientation(n):
    poly = circle(1.0, n, centre=(0.2, -0.1), start_rad=0.37)
    m = Moments.from_polygon(poly)
    assert anisotropy(m) < 1e-12
    assert not alpha_observable(m)
    ring = Moments.from_polygon([poly, circle(0.6, n, centre=(0.2, -0.1), start_rad=0.37)])
    f = MomentFeatures.from_moments(ring, ring.m00, 0.15)
    assert not f.alpha_observable and np.isnan(f.s[3])


def test_rasterised_ring_is_not_observable_but_a_keyed_ring_is():
    ring = _ring_mask(320.4, 240.2, 90, 60)
    assert not alpha_observable(Moments.from_mask(ring))
    keyed = ring.copy()
    keyed[228:253, 410:440] = True  # a tab outside the ring at +x
    mk = Moments.from_mask(keyed)
    assert alpha_observable(mk)
    f = MomentFeatures.from_moments(mk, mk.m00, 0.15)
    assert f.alpha_observable and abs(f.s[3]) < np.deg2rad(2)  # the tab lies along +x
    # rotating the keyed shape rotates alpha by the same angle
    c, s = np.cos(0.4), np.sin(0.4)
    tab0 = np.array([[90.5, -12.5], [120, -12.5], [120, 12.5], [90.5, 12.5]])  # disjoint
    tab = tab0 @ [[c, s], [-s, c]]
    ring_poly = [circle(90, 512), circle(60, 512)]
    m0 = Moments.from_polygon([*ring_poly, tab0])
    m1 = Moments.from_polygon([*ring_poly, tab])
    a0 = MomentFeatures.from_moments(m0, m0.m00, 0.15).s[3]
    a1 = MomentFeatures.from_moments(m1, m1.m00, 0.15).s[3]
    assert a1 - a0 == pytest.approx(0.4, abs=1e-9)


def test_bad_regions_are_clear_errors():
    with pytest.raises(RegionError, match="empty"):
        Moments.from_mask(np.zeros((4, 4), bool))
    with pytest.raises(RegionError, match="contour 0"):
        Moments.from_polygon(np.zeros((2, 2)))
    with pytest.raises(RegionError, match="2-D"):
        Moments.from_mask(np.zeros(5, bool))
    with pytest.raises(KeyError, match="orders up to 3"):
        Moments.from_polygon(circle(1.0, 8)).m(4, 0)
