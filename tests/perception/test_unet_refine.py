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

    def uncapped(beta, s_f, bright, s_b_max):
        return np.clip(beta * bright / np.maximum(s_f, 1e-6), 0.0, 1.0)

    monkeypatch.setattr(ur, "area_fraction", uncapped)
    assert np.count_nonzero(seg.segment(img)["peg"] & white) >= 3


def test_a_floor_pixel_a_grey_level_brighter_than_its_neighbours_is_no_highlight(monkeypatch):
    """A rendered frame (square trial 2 rep 3, seed 2246849125, left view, frame 204 of
    the U-Net bench with ``by_area``): the peg's dark side face (11, 85, 17) meets the
    floor (224, 224, 221) just above the red fixture. Floor pixels one grey level
    brighter than the floor beside them (225, 225, 222) passed the highlight test
    ("brighter than every background pixel near it") and were raised into the peg, the
    side line bent, and the peg fit failed for 46 frames in a row. With the test's
    ``HIGHLIGHT_MARGIN`` no floor pixel is peg and the peg point is measured; without
    the margin the floor pixels come back."""
    import qpservo.perception.unet_refine as ur
    from qpservo.perception.measure import measure_semantic
    from qpservo.perception.segmentation import OBJECTS
    from qpservo.perception.unet import MODELS_DIR, UNetSegmenter
    from qpservo.task.spec import Task

    img = cv2.cvtColor(cv2.imread(str(DATA / "square_t2r3_left_204.png")), cv2.COLOR_BGR2RGB)
    seg = UNetSegmenter(
        MODELS_DIR / "unet_stereo.onnx", chroma=("peg",), max_residual=0.2, by_area=True
    )
    px = img.astype(int)
    floor = (px.min(axis=2) >= 215) & (px.max(axis=2) - px.min(axis=2) <= 6)
    masks = seg.segment(img)
    assert np.count_nonzero(masks["peg"] & floor) == 0
    task = Task.from_yaml(Path(__file__).parents[2] / "tasks" / "square.yaml")
    task = task.model_copy(
        update={"perception": task.perception.model_copy(update={"segmenter": "unet"})}
    )
    raw = {n: masks[n].astype(np.uint8) * 255 for n in OBJECTS}
    uv = measure_semantic(img, "peg", task, raw=raw)
    assert np.all(np.isfinite(uv))

    monkeypatch.setattr(ur, "HIGHLIGHT_MARGIN", 0.0)
    assert np.count_nonzero(seg.segment(img)["peg"] & floor) >= 3


def _projected_beta(c: np.ndarray, f: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The chromaticity fraction of colours ``c`` (m, 3) on the line through the
    chromaticities of ``f`` and ``b`` (3,): least-squares projection."""
    from qpservo.perception.unet_refine import chromaticity

    cc, cf, cb = (chromaticity(x.reshape(-1, 1, 3)).reshape(-1, 3) for x in (c, f, b))
    d = cf - cb
    return (cc - cb) @ d[0] / (d[0] @ d[0])


def test_area_fraction_recovers_the_blend_of_any_background_brightness():
    """Closed form: blends ``c = a F + (1 - a) B`` of a peg face with grey backgrounds of
    several brightnesses (a dark gap, a finger, the white floor) and of the peg's two
    faces' brightnesses; the chromaticity fraction is projected independently
    (``_projected_beta``). ``area_fraction`` recovers ``a`` from the object's and the
    pixel's brightness alone wherever the pixel is brighter than the object (the brighter
    background's side); against a darker background it keeps ``beta``, which the
    darker blend's chromaticity overstates by at most ``a (1 - a) (S_F - S_B) / S``."""
    from qpservo.perception.unet_refine import area_fraction

    rng = np.random.default_rng(5)
    a = rng.uniform(0.05, 0.95, 200)
    for face in ((11.0, 84.0, 17.0), (16.0, 121.0, 24.0)):
        f = np.array(face)
        for grey in (32.0, 45.0, 70.0, 150.0, 216.0, 250.0):
            b = np.array([grey, grey, grey * 0.99])
            c = a[:, None] * f + (1 - a[:, None]) * b
            beta = _projected_beta(c, f, b)
            s_f, s_b, s = f.sum(), b.sum(), c.sum(axis=1)
            np.testing.assert_allclose(beta, a * s_f / s, atol=1e-3)  # the blend's chromaticity
            got = area_fraction(beta, np.full_like(a, s_f), s, np.full_like(a, s_b))
            if s_b > s_f:
                np.testing.assert_allclose(got, a, atol=2e-3)
                # a brighter background elsewhere in the window loosens the cap, no more
                wide = area_fraction(beta, np.full_like(a, s_f), s, np.full_like(a, 765.0))
                np.testing.assert_allclose(wide, a, atol=2e-3)
            else:
                np.testing.assert_allclose(got, beta, atol=1e-6)
                assert np.all(got - a <= a * (1 - a) * (s_f - s_b) / s + 1e-3)


def _gap_image() -> tuple[np.ndarray, np.ndarray]:
    """The square peg's side face (columns < 20) beside a 2 px dark gap and then the
    finger's bright grey (from the start frame of square trial 3 rep 5, right view);
    column 20 a blend of the face and the gap covering ``a`` (0.1 to 0.9 by row)."""
    face, gap, finger = (
        np.array(x, np.float32) for x in ((11, 84, 17), (31, 32, 35), (217, 217, 214))
    )
    img = np.zeros((40, 40, 3), np.float32)
    img[:, :20], img[:, 21:23], img[:, 23:] = face, gap, finger
    a = np.linspace(0.1, 0.9, 40)
    img[:, 20] = a[:, None] * face + (1 - a[:, None]) * gap
    return np.round(img).astype(np.uint8), a


def _old_band_area(beta, bright, inner, outer, band, *, window_px):
    """15e's weighting: the window's mean object and background brightnesses."""
    box = (window_px, window_px)

    def mean(side):
        w = side.astype(np.float32)
        n = cv2.boxFilter(w, -1, box, normalize=False)[band]
        return cv2.boxFilter(bright * w, -1, box, normalize=False)[band] / np.maximum(n, 1e-6)

    s_f, s_b, s = mean(inner), mean(outer), bright[band]
    area = beta * s_b / np.maximum((1 - beta) * s_f + beta * s_b, 1e-6)
    by_brightness = np.clip((s_b - s) / np.maximum(s_b - s_f, 1e-6), 0, 1)
    return np.where(s_b > s_f, np.maximum(beta, np.minimum(area, by_brightness)), area)


def test_a_dark_gap_in_the_band_does_not_borrow_the_bright_background(monkeypatch):
    """The peg's face, a dark gap narrower than the band, then a bright finger: the gap's
    blends with the face are weighted by the pixel's own brightness, not by the bright
    finger beyond the band (which took them into the peg: 15e's window means)."""
    import qpservo.perception.unet_refine as ur

    img, a = _gap_image()
    mask = np.zeros((40, 40), bool)
    mask[:, :23] = True  # the network's mask reaches over the gap
    kw = dict(chroma=True, by_area=True, max_residual=0.2, band_px=3, inner_band_px=5, window_px=17)
    cov, (rows, cols) = object_coverage(img, mask, **kw)
    full = np.zeros((40, 40), np.float32)
    full[rows, cols] = cov
    inner = slice(8, 32)
    # beta itself: darker than the face, the blend keeps its chromaticity fraction, which
    # overstates a by at most a (1 - a) (S_F - S_gap) / S = 0.034 (and the uint8 rounding)
    assert np.all(np.abs(full[inner, 20] - a[inner]) < 0.05)
    assert np.all(full[:, 21:23] == 0.0)  # the gap itself
    monkeypatch.setattr(ur, "band_area", _old_band_area)
    cov, _ = object_coverage(img, mask, **kw)
    full[rows, cols] = cov
    assert np.count_nonzero((full[inner, 20] >= 0.5) & (a[inner] < 0.4)) > 5


def test_the_bench_start_frame_keeps_the_peg_edge_off_the_dark_gap(monkeypatch):
    """A rendered frame: the start of square trial 3 rep 5 (seed 3035078992), right view,
    where 15e's weighting took the dark gap between the peg's side face and a finger into
    the peg (and the peg fit failed at selection in both controllers): against the
    segmentation render, at most 3 wrong peg pixels along that edge (15e: 15)."""
    import qpservo.perception.unet_refine as ur
    from qpservo.perception.unet import MODELS_DIR, UNetSegmenter

    img = cv2.cvtColor(cv2.imread(str(DATA / "square_t3r5_start_right.png")), cv2.COLOR_BGR2RGB)
    truth = cv2.imread(str(DATA / "square_t3r5_start_right_peg.png"), cv2.IMREAD_GRAYSCALE) > 0
    seg = UNetSegmenter(
        MODELS_DIR / "unet_stereo.onnx", chroma=("peg",), max_residual=0.2, by_area=True
    )

    def wrong_on_the_gap_edge() -> int:
        extra = seg.segment(img)["peg"] & ~truth
        return int(np.count_nonzero(extra[110:160, 384:392]))

    assert wrong_on_the_gap_edge() <= 3
    monkeypatch.setattr(ur, "band_area", _old_band_area)
    assert wrong_on_the_gap_edge() >= 10


def test_the_loop_segmenter_takes_the_stereo_family_by_area(monkeypatch):
    """``perception.segmenter: unet`` builds its segmenter with ``unet.BY_AREA["stereo"]``
    (on main before 15f it did not read it), whichever it is."""
    from qpservo.perception import segmentation, unet

    for flag in (True, False):
        monkeypatch.setitem(unet.BY_AREA, "stereo", flag)
        segmentation.unet_segmenter.cache_clear()
        assert segmentation.unet_segmenter(None).by_area is flag
    segmentation.unet_segmenter.cache_clear()
