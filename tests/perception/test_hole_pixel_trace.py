"""The opening closed with the peg's pixels is traced on the pixel grid; where that trace
fails the polygon test and the peg is nowhere near the fixture, the segmentation's own
(sub-pixel) rim is measured. Rendered: hexagon_tight trial 2, seed 2628643217, the right
view of the start pose (the bench's "hole opening is not a 6-gon" at selection)."""

import numpy as np
import pytest

from qpservo.perception.geometry import polygon_approx
from qpservo.perception.hole import hole_points
from qpservo.perception.points import SemanticError
from qpservo.perception.segmentation import contours_of, largest_component, segment
from qpservo.task.spec import Task


@pytest.fixture(scope="module")
def right_view():
    import sim.world as sw

    task = Task.from_yaml("tasks/hexagon_tight.yaml")
    with sw.open_world(task, seed=2628643217, trial=2) as w:
        image = w.render("right")
        truth = np.asarray(w.truth().hole_px["right"], float)
    return segment(image, task.perception, view="right"), truth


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
