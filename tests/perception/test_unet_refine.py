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


def test_chromaticity_coverage_is_the_blend_fraction_of_a_dark_object_on_a_bright_floor():
    """A blend pixel ``c = a F + (1 - a) B`` of a dark green object on a bright floor: its
    chromaticity is the chromaticities' blend weighted by brightness, ``b = a S_F / (a S_F
    + (1 - a) S_B)`` (0.12 for a = 0.4 here), so unmixing chromaticity alone puts the edge
    far inside the object; the refinement maps it back to ``a`` (closed form, no blur)."""
    F, B = np.array([15.0, 60.0, 20.0]), np.array([210.0, 200.0, 190.0])
    img = np.zeros((40, 40, 3), np.float32)
    img[:, :] = B
    img[:, :20] = F
    a = np.linspace(0.1, 0.9, 40)  # column 20: a different coverage on every row
    img[:, 20] = a[:, None] * F + (1 - a[:, None]) * B
    mask = np.zeros((40, 40), bool)
    mask[:, :21] = True
    cov, (rows, cols) = object_coverage(np.round(img).astype(np.uint8), mask, chroma=True)
    full = np.zeros((40, 40), np.float32)
    full[rows, cols] = cov
    inner = slice(8, 32)  # rows whose windows see one edge only
    np.testing.assert_allclose(full[inner, 20], a[inner], atol=0.02)
    s_f, s_b = F.sum(), B.sum()
    beta = a * s_f / (a * s_f + (1 - a) * s_b)
    assert np.all(np.abs(beta[inner] - a[inner]) > 0.05)  # what chromaticity alone gives


def test_third_colour_is_dropped_but_noise_is_not(monkeypatch):
    """Beside a dark peg-green object on fixture red, a black stripe one pixel wide in the
    band is a third colour (dropped, ``max_residual``); the object's own sensor noise
    (sigma 5 grey levels on a dark object: its chromaticity is noisy) is not: the noise
    allowance keeps the noisy band pixels that the plain residual test
    (``THIRD_NOISE_SIGMAS = 0``) drops."""
    import qpservo.perception.unet_refine as ur

    rng = np.random.default_rng(3)
    G, R = np.array([12.0, 50.0, 16.0]), np.array([120.0, 25.0, 25.0])
    img = np.zeros((40, 40, 3), np.float32)
    img[:, :] = R
    img[:, :20] = G
    img[:, :20] += rng.normal(0, 5, (40, 20, 3))
    img[20:, 20] = (2, 2, 2)  # the opening's black, lower half of the edge column
    img = np.clip(np.round(img), 0, 255).astype(np.uint8)
    mask = np.zeros((40, 40), bool)
    mask[:, :21] = True

    def coverage() -> np.ndarray:
        cov, (rows, cols) = object_coverage(
            img, mask, chroma=True, max_residual=0.2, inner_band_px=4, window_px=13
        )
        full = np.zeros((40, 40), np.float32)
        full[rows, cols] = cov
        return full

    full = coverage()
    assert np.all(full[24:36, 20] == 0.0)  # the black stripe: not the object
    assert np.count_nonzero(full[4:36, 16:20] < 0.5) <= 1  # noisy object pixels: kept
    monkeypatch.setattr(ur, "THIRD_NOISE_SIGMAS", 0.0)
    assert np.count_nonzero(coverage()[4:36, 16:20] < 0.5) > 5  # without the allowance
