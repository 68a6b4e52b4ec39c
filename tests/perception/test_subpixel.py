"""Sub-pixel outlines (``qpservo.perception.subpixel``) on exact-coverage renders: a green
peg whose bottom edge runs over a thin red band into the dark opening (the square's view
over the hole), measured against the edge's known position."""

import numpy as np
import pytest

from qpservo.perception.segmentation import contours_of
from qpservo.perception.subpixel import dark_beyond, object_edges, refine_contour

GREEN, RED, DARK, GREY = (17, 129, 26), (250, 35, 35), (37, 32, 26), (225, 225, 222)
K = 16  # supersampling of the box-filtered render


def _render(bottom_v: float, band_px: float, below) -> tuple[np.ndarray, np.ndarray]:
    """A 60 x 60 RGB image, each pixel the mean of K x K samples: the peg (columns 12-48,
    rows 8 to ``bottom_v``) on grey, a red band ``band_px`` thick under its bottom edge,
    then ``below`` (an RGB colour) to row 52. Returns the image and the peg's
    coverage (60, 60)."""
    s = (np.arange(60 * K) + 0.5) / K - 0.5  # sample centres in pixel coordinates
    u, v = np.meshgrid(s, s)
    img = np.empty(u.shape + (3,))
    img[:] = GREY
    cols = (u > 4) & (u < 56)
    img[cols & (v >= bottom_v) & (v < 52)] = below
    img[cols & (v >= bottom_v) & (v < bottom_v + band_px)] = RED
    peg = (u > 12.2) & (u < 48.2) & (v > 8.4) & (v < bottom_v)
    img[peg] = GREEN
    box = img.reshape(60, K, 60, K, 3).mean(axis=(1, 3))
    cov = peg.reshape(60, K, 60, K).mean(axis=(1, 3))
    return np.round(box).astype(np.uint8), cov


def _sel(contour: np.ndarray) -> np.ndarray:
    """(N,) bool: the contour points on the peg's bottom edge, away from its corners."""
    return (contour[:, 1] > 35) & (contour[:, 0] > 16) & (contour[:, 0] < 44)


def _bottom(contour: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """The points' v on the peg's bottom edge."""
    return pts[_sel(contour), 1]


@pytest.mark.parametrize("phase", [0.1, 0.35, 0.6, 0.85])
def test_bottom_edge_over_a_red_band_and_the_dark_is_found_by_area(phase):
    """Edge at row 40 + phase, a 0.6 px red band, then the dark opening: the outline is
    within 0.04 px of the true edge; the free-brightness unmixing alone is off by more
    than 0.1 px for some phase (what the count by area replaces)."""
    img, cov = _render(40.0 + phase, 0.6, DARK)
    contour, _ = contours_of(cov >= 0.5)
    true_v = 40.0 + phase  # the edge, in pixel-centre coordinates
    got = _bottom(contour, object_edges(contour, img, "peg"))
    assert np.abs(got - true_v).max() < 0.04
    assert dark_beyond(contour, img, inward=1.0)[_sel(contour)].all()


def test_the_unmixing_alone_is_biased_over_the_band():
    """The reason for the count: over the red band and the dark, ``refine_contour``'s
    crossing sits > 0.1 px off the edge at some phase."""
    worst = 0.0
    for phase in (0.1, 0.35, 0.6, 0.85):
        img, cov = _render(40.0 + phase, 0.6, DARK)
        contour, _ = contours_of(cov >= 0.5)
        got = _bottom(contour, refine_contour(contour, img, "peg"))
        worst = max(worst, float(np.abs(got - (40.0 + phase)).max()))
    assert worst > 0.1


def test_over_grey_and_red_the_outline_is_the_unmixing():
    """No dark background: ``object_edges`` is ``refine_contour`` point for point (the
    count by area is used only where the unmixing cannot work)."""
    for below in (GREY, RED):
        img, cov = _render(40.35, 0.6, below)
        contour, _ = contours_of(cov >= 0.5)
        assert not dark_beyond(contour, img, inward=1.0).any()
        np.testing.assert_array_equal(
            object_edges(contour, img, "peg"), refine_contour(contour, img, "peg")
        )


def test_the_hole_outline_is_never_counted():
    """``object_edges`` of the fixture ('hole') is the unmixing even over the dark."""
    img, cov = _render(40.35, 0.6, DARK)
    contour, _ = contours_of(cov >= 0.5)
    np.testing.assert_array_equal(
        object_edges(contour, img, "hole"), refine_contour(contour, img, "hole")
    )


def test_a_side_over_the_dark_is_the_unmixing():
    """The same render turned a quarter (the band and the dark beside the peg's side, the
    edge's normal along u): not counted by area (a prism's grazing side faces are
    narrower than the window), ``object_edges`` is ``refine_contour`` point for point."""
    img, cov = _render(40.35, 0.6, DARK)
    img, cov = np.ascontiguousarray(np.rot90(img)), np.rot90(cov)
    contour, _ = contours_of(cov >= 0.5)
    assert dark_beyond(contour, img, inward=1.0).any()
    np.testing.assert_array_equal(
        object_edges(contour, img, "peg"), refine_contour(contour, img, "peg")
    )
