"""The classical port segmenter on synthetic images (antialiased drawing), and its
sub-pixel coverage against the exact region."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from qpservo.features import Moments
from qpservo.perception.port_segmentation import (
    ClassicalPortSegmenter,
    SegmentationFailed,
    Segmenter,
)
from qpservo.testing.planar_projector import circle

PAINT, STEEL, OPENING = (
    np.array([140, 20, 25.0]),
    np.array([200, 202, 206.0]),
    np.array([8, 8, 9.0]),
)


def _coverage(inside, shape=(480, 640), k=8):
    """Exact-ish pixel coverage (H, W) of a region given by ``inside(x, y)``: k x k
    sub-samples per pixel (pixel (r, c) spans [c - 0.5, c + 0.5] x [r - 0.5, r + 0.5])."""
    h, w = shape
    off = (np.arange(k) + 0.5) / k - 0.5
    ys = (np.arange(h)[:, None] + off[None, :]).ravel()
    xs = (np.arange(w)[:, None] + off[None, :]).ravel()
    return inside(xs[None, :], ys[:, None]).reshape(h, k, w, k).mean(axis=(1, 3))


def _image(cx, cy, r_out, r_in, hinge: bool):
    """A rendered-like image: coverages composited linearly (a blurred edge is a blend)."""
    d2 = lambda x, y: (x - cx) ** 2 + (y - cy) ** 2  # noqa: E731
    disc = _coverage(lambda x, y: d2(x, y) <= r_out**2)
    hole = _coverage(lambda x, y: d2(x, y) <= r_in**2)
    steel = disc - hole
    polys = [circle(r_out, 2048, centre=(cx, cy)), circle(r_in, 2048, centre=(cx, cy))]
    if hinge:
        x0, x1, y0, y1 = cx + 57.3, cx + 78.1, cy - 12.2, cy + 12.6
        steel = steel + _coverage(lambda x, y: (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1))
        polys.append(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]))
    img = (
        PAINT * (1 - steel - hole)[..., None] + STEEL * steel[..., None] + OPENING * hole[..., None]
    )
    return np.round(img).astype(np.uint8), polys


@pytest.mark.parametrize("hinge", [True, False])
def test_ring_and_hinge_found_and_soft_moments_are_subpixel(hinge):
    seg = ClassicalPortSegmenter()
    assert isinstance(seg, Segmenter)
    rng = np.random.default_rng(1)
    for _ in range(3):
        cx, cy = 320 + rng.uniform(-30, 30), 240 + rng.uniform(-30, 30)
        img, polys = _image(cx, cy, 52.0, 34.0, hinge)
        masks = seg.segment(img)
        exact = Moments.from_polygon(polys)
        soft = Moments.from_mask(masks["port_top_soft"])
        hard = Moments.from_mask(masks["port_top"])
        assert np.hypot(soft.xg - exact.xg, soft.yg - exact.yg) < 0.05
        assert abs(soft.m00 / exact.m00 - 1) < 2e-3
        assert abs(hard.m00 / exact.m00 - 1) < 3e-2
        ring_only = Moments.from_mask(masks["ring"]).m00
        assert (masks["port_top"].sum() > masks["ring"].sum()) == hinge
        assert ring_only > 0.9 * np.pi * (52**2 - 34**2)


def test_no_ring_is_a_clear_failure():
    img = np.zeros((120, 160, 3), np.uint8)
    img[:] = (140, 20, 25)
    cv2.rectangle(img, (20, 20), (60, 60), (200, 200, 200), -1)  # steel, but no hole
    with pytest.raises(SegmentationFailed, match="ring-shaped"):
        ClassicalPortSegmenter().segment(img)
    with pytest.raises(ValueError, match="uint8 RGB"):
        ClassicalPortSegmenter().segment(np.zeros((4, 4)))
