"""The opening closed with the peg's pixels is traced on the pixel grid; where that trace
fails the polygon test and the peg is nowhere near the fixture, the segmentation's own
(sub-pixel) rim is measured, then the rim of the mask opened by a small disc. Rendered:
hexagon_tight trial 2, the right view of the start pose, seeds 2628643217 and 1080669786
(the bench's "hole opening is not a 6-gon" at selection)."""

import cv2
import numpy as np
import pytest

from qpservo.perception.geometry import polygon_approx
from qpservo.perception.hole import despurred_rim, hole_points
from qpservo.perception.points import SemanticError
from qpservo.perception.segmentation import contours_of, largest_component, segment
from qpservo.task.spec import Task


def _right_view(seed: int):
    import sim.world as sw

    task = Task.from_yaml("tasks/hexagon_tight.yaml")
    with sw.open_world(task, seed=seed, trial=2) as w:
        image = w.render("right")
        truth = np.asarray(w.truth().hole_px["right"], float)
    return segment(image, task.perception, view="right"), truth


@pytest.fixture(scope="module")
def right_view():
    return _right_view(2628643217)


def test_pixel_trace_fails_the_hexagon_test_the_rim_passes(right_view):
    masks, _ = right_view
    both, _ = largest_component(((masks["hole"].mask | masks["peg"].mask) * 255).astype(np.uint8))
    trace = contours_of(both)[1][0]
    assert polygon_approx(trace, 6) is None  # the case this fallback is for
    assert polygon_approx(masks["hole"].inner[0], 6) is not None


def test_far_peg_falls_back_to_the_segmented_rim(right_view):
    masks, truth = right_view
    pts = hole_points(
        masks["hole"].inner, "hexagon", occluder=masks["peg"].mask, mask=masks["hole"].mask
    )
    assert np.hypot(*(pts["hole_top_center"] - truth)) < 0.3


def test_a_peg_touching_the_fixture_does_not_fall_back(right_view):
    masks, _ = right_view
    hole = masks["hole"].mask
    touching = np.zeros_like(hole)
    vs, us = np.nonzero(hole)
    i = int(np.argmin(us))  # the fixture's leftmost pixel: on its outer edge, off the rim
    touching[vs[i] - 2 : vs[i] + 3, us[i] - 4 : us[i] + 1] = True
    with pytest.raises(SemanticError, match="6-gon"):
        hole_points(masks["hole"].inner, "hexagon", occluder=touching, mask=hole)


def test_stray_red_pixels_in_the_opening_are_opened_away():
    masks, truth = _right_view(1080669786)
    both, _ = largest_component(((masks["hole"].mask | masks["peg"].mask) * 255).astype(np.uint8))
    assert polygon_approx(contours_of(both)[1][0], 6) is None
    assert polygon_approx(masks["hole"].inner[0], 6) is None  # both traces fail here
    assert polygon_approx(despurred_rim(masks["hole"].mask)[0], 6) is not None
    pts = hole_points(
        masks["hole"].inner, "hexagon", occluder=masks["peg"].mask, mask=masks["hole"].mask
    )
    assert np.hypot(*(pts["hole_top_center"] - truth)) < 0.3


def test_opening_keeps_a_convex_polygonal_opening():
    mask = np.zeros((120, 160), np.uint8)
    outer = np.array([[20, 20], [140, 20], [140, 100], [20, 100]], np.int32)
    hexagon = np.array([[50, 60], [65, 35], [95, 35], [110, 60], [95, 85], [65, 85]], np.int32)
    cv2.fillPoly(mask, [outer], 1)
    cv2.fillPoly(mask, [hexagon], 0)
    plain = contours_of(mask.astype(bool))[1][0]
    opened = despurred_rim(mask.astype(bool))[0]
    assert len(opened) == len(plain)
    assert np.abs(np.sort(opened, axis=0) - np.sort(plain, axis=0)).max() <= 1.0
