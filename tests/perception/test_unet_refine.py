"""The learned masks' edges placed by the image (unet_refine): on a rendered-like disc
with a known sub-pixel radius, a mask 1.5 px too large or too small comes back to the
true edge; without contrast the mask is kept; two objects stay disjoint."""

import cv2
import numpy as np

from qpservo.perception.segmentation import iou
from qpservo.perception.unet_refine import object_coverage, refine_masks

H, W = 120, 160


def disc_image(radius: float, *, fg=(40, 200, 60), bg=(90, 90, 100), blur: float = 0.8):
    """A disc of sub-pixel radius centred on pixel (80, 60), 8x supersampled then
    area-averaged (an anti-aliased render), then a slight blur."""
    k = 8
    vv, uu = np.mgrid[0 : H * k, 0 : W * k]
    fine = ((uu + 0.5) / k - 80.5) ** 2 + ((vv + 0.5) / k - 60.5) ** 2 < radius**2
    cover = cv2.resize(fine.astype(np.float32), (W, H), interpolation=cv2.INTER_AREA)
    cover = cv2.GaussianBlur(cover, (0, 0), blur)
    img = cover[..., None] * np.array(fg, np.float32) + (1 - cover[..., None]) * np.array(bg)
    return np.round(img).astype(np.uint8)


def disc(radius: float) -> np.ndarray:
    """The pixels whose centres are within ``radius`` of pixel (80, 60)."""
    v, u = np.mgrid[0:H, 0:W]
    return (u - 80.0) ** 2 + (v - 60.0) ** 2 < radius**2


def test_a_coarse_mask_comes_back_to_the_true_edge():
    img = disc_image(20.3)
    truth = disc(20.3)  # the pixels whose centres are inside the true edge
    for radius, band in ((21.3, 2), (19.3, 2), (21.8, 3), (18.8, 3)):
        coarse = disc(radius)
        out = refine_masks(img, {"peg": coarse}, band_px=band)["peg"]
        wrong = np.count_nonzero(out ^ truth)
        assert wrong < 0.25 * np.count_nonzero(coarse ^ truth), (radius, band)
        assert iou(out, truth) > 0.96  # the coarse masks: 0.86-0.91


def test_coverage_is_one_inside_zero_outside_and_a_fraction_on_the_band():
    img = disc_image(20.3)
    cov, (rows, cols) = object_coverage(img, disc(20.8), band_px=3)
    full = np.zeros((H, W), np.float32)
    full[rows, cols] = cov
    assert full[60, 80] == 1.0 and full[60, 80 + 25] == 0.0
    edge = full[60, 80 + 20]  # the pixel the true edge runs through
    assert 0.05 < edge < 0.95
    assert abs(full.sum() - np.pi * 20.3**2) < 10  # the soft area is the disc's (+-0.08 px)


def test_without_contrast_the_mask_is_kept():
    img = disc_image(20.3, fg=(100, 100, 100), bg=(104, 102, 100))
    coarse = disc(21.8)
    out = refine_masks(img, {"peg": coarse}, band_px=2)["peg"]
    np.testing.assert_array_equal(out, coarse)


def test_two_objects_stay_disjoint_and_an_empty_mask_stays_empty():
    img = disc_image(20.3)
    a, b = disc(21.8), disc(21.8) & (np.mgrid[0:H, 0:W][1] > 80)
    out = refine_masks(img, {"peg": a & ~b, "hole": b, "none": np.zeros((H, W), bool)})
    assert not (out["peg"] & out["hole"]).any() and not out["none"].any()
    assert iou(out["peg"] | out["hole"], disc(20.3)) > 0.97
