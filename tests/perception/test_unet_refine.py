"""The learned masks' edges placed by the image (unet_refine): on a rendered-like disc
with a known sub-pixel radius, a mask 1.5 px too large or too small comes back to the
true edge; without contrast the mask is kept; two objects stay disjoint."""

from pathlib import Path

import cv2
import numpy as np

from qpservo.perception.segmentation import iou
from qpservo.perception.unet_refine import object_coverage, refine_masks

H, W = 120, 160
DATA = Path(__file__).parent / "data"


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
    cov, (rows, cols) = object_coverage(
        np.round(img).astype(np.uint8), mask, chroma=True, by_area=True
    )
    full = np.zeros((40, 40), np.float32)
    full[rows, cols] = cov
    inner = slice(8, 32)  # rows whose windows see one edge only
    np.testing.assert_allclose(full[inner, 20], a[inner], atol=0.02)
    s_f, s_b = F.sum(), B.sum()
    beta = a * s_f / (a * s_f + (1 - a) * s_b)
    assert np.all(np.abs(beta[inner] - a[inner]) > 0.05)  # what chromaticity alone gives


def _edge_image(sigma: float, *, black: bool, seed: int = 3) -> np.ndarray:
    """A dark peg-green object (columns < 20) on fixture red, Gaussian noise of deviation
    ``sigma`` grey levels; ``black``: the edge column's lower half is the opening's black."""
    rng = np.random.default_rng(seed)
    img = np.zeros((40, 40, 3), np.float32)
    img[:, :] = (120.0, 25.0, 25.0)
    img[:, :20] = (12.0, 50.0, 16.0)
    img += rng.normal(0, sigma, img.shape)
    if black:
        img[20:, 20] = (2, 2, 2)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def _coverage(img: np.ndarray) -> np.ndarray:
    mask = np.zeros((40, 40), bool)
    mask[:, :21] = True
    cov, (rows, cols) = object_coverage(
        img, mask, chroma=True, max_residual=0.2, inner_band_px=4, window_px=13
    )
    full = np.zeros((40, 40), np.float32)
    full[rows, cols] = cov
    return full


def test_third_colour_is_dropped_but_noise_is_not(monkeypatch):
    """A black stripe one pixel wide in the band beside a dark peg-green object on fixture
    red, in a frame with little noise (sigma 1), is a third colour (dropped,
    ``max_residual``). In a noisy frame (sigma 5) the object's noisy band pixels are kept:
    the plain residual test (``THIRD_NOISE_SIGMAS = 0``) drops them, their chromaticity
    being noisy. (The price: in such a frame a near-black pixel's chromaticity is noise
    too, and the test no longer calls it a third colour.)"""
    import qpservo.perception.unet_refine as ur

    assert np.all(_coverage(_edge_image(1.0, black=True))[24:36, 20] == 0.0)
    noisy = _edge_image(5.0, black=False)
    assert np.count_nonzero(_coverage(noisy)[4:36, 16:20] < 0.5) <= 1
    monkeypatch.setattr(ur, "THIRD_NOISE_SIGMAS", 0.0)
    assert np.count_nonzero(_coverage(noisy)[4:36, 16:20] < 0.5) > 5


def test_noise_sigma_recovers_a_known_deviation_and_ignores_ramps_and_edges():
    """Gaussian noise of known deviation on a flat grey, on a steep ramp, and on a disc
    image with edges: ``noise_sigma`` within 5 % (0 for a noise-free flat image)."""
    from qpservo.perception.unet_refine import noise_sigma

    rng = np.random.default_rng(0)
    assert noise_sigma(np.full((50, 50, 3), 90, np.uint8)) == 0.0
    ramp = np.linspace(0, 80, 160)[None, :, None]
    for s in (2.0, 5.0, 10.0):
        noise = rng.normal(0, s, (120, 160, 3))
        for base in (np.full((120, 160, 3), 100.0), 60 + ramp + 0 * noise):
            img = np.clip(np.round(base + noise), 0, 255).astype(np.uint8)
            assert abs(noise_sigma(img) - s) < 0.05 * s, (s, noise_sigma(img))
        edges = disc_image(20.3, blur=0.3).astype(np.float64) + noise
        img = np.clip(np.round(edges), 0, 255).astype(np.uint8)
        assert abs(noise_sigma(img) - s) < 0.05 * s + 0.1


def test_a_floor_pixel_beside_a_mixed_background_is_not_raised_into_the_object(monkeypatch):
    """A rendered frame (square trial 3, lights x1.6, right view, tick 205 of
    ``seg_episode_bench``): the peg's dark side face meets the white floor beside the red
    fixture. Raising the chromaticity fraction by the floor's brightness alone took pure
    floor pixels into the peg (and the peg fit failed for 46 frames); capped by the
    pixel's own brightness, no floor-white pixel is peg."""
    import qpservo.perception.unet_refine as ur
    from qpservo.perception.unet import MODELS_DIR, UNetSegmenter

    img = cv2.cvtColor(cv2.imread(str(DATA / "square_t3_x1.6_right_205.png")), cv2.COLOR_BGR2RGB)
    seg = UNetSegmenter(
        MODELS_DIR / "unet_stereo.onnx", chroma=("peg",), max_residual=0.2, by_area=True
    )
    white = img.min(axis=2) >= 250
    assert np.count_nonzero(seg.segment(img)["peg"] & white) == 0

    def uncapped(beta, s_f, s_b, bright):
        return beta * s_b / np.maximum((1.0 - beta) * s_f + beta * s_b, 1e-6)

    monkeypatch.setattr(ur, "area_fraction", uncapped)
    assert np.count_nonzero(seg.segment(img)["peg"] & white) >= 3
