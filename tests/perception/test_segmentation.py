"""Segmentation and AKAZE candidates on synthetic renders with exact masks."""

import numpy as np
import pytest

from qpservo.perception.candidates import dedup_sort, format_candidates, object_candidates
from qpservo.perception.segmentation import SegmentationError, contours_of, iou, segment
from qpservo.settings import PerceptionSettings
from qpservo.testing.synth import LEFT, RIGHT, Scene, render

S = PerceptionSettings()


@pytest.mark.parametrize("shape", ["cylinder", "square", "hexagon"])
@pytest.mark.parametrize("light", [0.6, 1.0, 1.4])
def test_iou_against_exact_masks(shape, light):
    for cam in (LEFT, RIGHT):
        img, exact, _ = render(Scene(shape=shape, light=light, peg_yaw=0.4), cam)
        seg = segment(img, S)
        for o in ("peg", "hole"):
            assert iou(seg[o].mask, exact[o]) > 0.95, (o, shape, light)
        assert seg["hole"].inner, "the red mask keeps the opening as an inner contour"


def test_missing_object_is_a_clear_error():
    img, _, _ = render(Scene(), LEFT)
    img[..., :] = 128  # grey: nothing green or red
    with pytest.raises(SegmentationError, match="peg not found in the left image"):
        segment(img, S, view="left")


def test_bad_images_are_refused():
    with pytest.raises(ValueError, match="uint8"):
        segment(np.zeros((10, 10, 3)), S)
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        segment(np.zeros((10, 10), np.uint8), S)


def test_iou_basics():
    a = np.zeros((4, 4), bool)
    b = a.copy()
    a[:2], b[1:3] = True, True
    assert iou(a, b) == pytest.approx(1 / 3)
    with pytest.raises(ValueError):
        iou(a, np.zeros((3, 3), bool))


def test_candidates_lie_in_the_dilated_mask_sorted_and_distinct():
    img, _, _ = render(Scene(shape="square", peg_yaw=0.5), LEFT)
    seg = segment(img, S)
    for o in ("peg", "hole"):
        c = object_candidates(img, seg[o].mask, S)
        assert 8 <= len(c) <= S.max_candidates
        keys = list(zip(c[:, 1], c[:, 0], strict=True))
        assert keys == sorted(keys)
        d = np.linalg.norm(c[:, None] - c[None], axis=2) + np.eye(len(c)) * 99
        assert d.min() >= S.dedup_px
        vs, us = np.nonzero(seg[o].mask)
        grid = np.stack([us, vs], 1)
        near = [np.min(np.abs(grid - p).max(axis=1)) for p in c]
        assert max(near) <= S.mask_dilate_px + 1


def test_dedup_keeps_the_strongest():
    pts = np.array([[10.0, 10.0], [10.5, 10.0], [30.0, 5.0]])
    out = dedup_sort(pts, np.array([1.0, 2.0, 0.5]), min_dist_px=2.0)
    assert out.tolist() == [[30.0, 5.0], [10.5, 10.0]]


def test_format_is_the_papers():
    assert format_candidates(np.array([[363, 128], [314, 140.5]])) == (
        "u=363.00, v=128.00 u=314.00, v=140.50"
    )


def test_subpixel_refinement_finds_a_straight_anti_aliased_edge():
    from qpservo.perception.subpixel import refine_contour

    # a green half-plane with its edge at u = 100.3 (exact coverage, linear mixing)
    w, h, edge = 200, 60, 100.3
    cover = np.clip(edge - (np.arange(w) - 0.5), 0, 1)[None, :].repeat(h, 0)
    green, grey = np.array([30, 190, 40]), np.array([150, 150, 140])
    img = (cover[..., None] * green + (1 - cover[..., None]) * grey).round().astype(np.uint8)
    mask = cover >= 0.5
    mask[:, :5] = False  # a closed region away from the border
    mask[:5], mask[-5:] = False, False
    c, _ = contours_of(mask)
    right = np.abs(c[:, 0] - c[:, 0].max()) < 0.5
    right &= (c[:, 1] > 10) & (c[:, 1] < h - 10)
    r = refine_contour(c, img, "peg")
    assert abs(c[right, 0].mean() - edge) > 0.25  # the pixel contour is off
    assert abs(r[right, 0].mean() - edge) < 0.1  # the refined one is on the edge
