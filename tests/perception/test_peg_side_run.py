"""A peg side whose top a gripper finger hides is short, and the simplified hull cuts its
blunt bottom corner with a chord: the side is found by the straight contour run it lies on
(``peg_outline.straight_run``). Rendered: hexagon trial 3, seed 1589420220, the right view
13.5 mm above the rim (the 180-episode bench's "peg point lost in the right view 46
frames", both controllers), two frames of the descent cropped at (u, v) = (290, 200); the
true image of the peg's right vertical edge (its two vertices, projected by the world)."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from qpservo.perception import peg_outline
from qpservo.perception.measure import start_plane
from qpservo.perception.peg import peg_geometry
from qpservo.perception.peg_outline import straight_run
from qpservo.perception.segmentation import segment_object
from qpservo.task.spec import Task

DATA = Path(__file__).parent / "data"
OFFSET = np.array([290.0, 200.0])
IMAGE_SIZE = (640, 480)
#: frame -> the true right vertical edge (top vertex, bottom vertex) [px], full image
TRUE_RIGHT_EDGE = {
    195: ((400.14, 234.21), (394.62, 305.75)),
    198: ((400.06, 235.98), (394.56, 307.30)),
}
#: frame -> the true image of the bottom face's centre [px] (the projected face's diagonals)
TRUE_PEG_POINT = {195: (353.292, 309.974), 198: (353.292, 311.532)}


@pytest.fixture(scope="module")
def task():
    return Task.from_yaml("tasks/hexagon.yaml")


def _contour(task, frame: int) -> np.ndarray:
    path = DATA / f"hexagon_t3_right_{frame}_u290_v200.png"
    crop = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
    return segment_object(crop, "peg", task.perception).outer + OFFSET


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _hull_edges(contour: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    hull = cv2.convexHull(contour.astype(np.float32))
    poly = cv2.approxPolyDP(hull, 1.0, True).reshape(-1, 2).astype(float)
    return [(poly[i], poly[(i + 1) % len(poly)]) for i in range(len(poly))]


@pytest.mark.parametrize("frame", sorted(TRUE_RIGHT_EDGE))
def test_the_short_right_side_is_found_on_its_true_edge(task, frame):
    contour = _contour(task, frame)
    height = np.ptp(contour[:, 1])
    top, bottom = (np.array(p) for p in TRUE_RIGHT_EDGE[frame])
    # the case: the hull edge on the true side is shorter than the length test's 15 %
    on_side = [
        (p, q)
        for p, q in _hull_edges(contour)
        if max(abs(_cross(q - p, x - p)) / np.hypot(*(q - p)) for x in (top, bottom)) < 1.0
    ]
    assert on_side and all(np.hypot(*(q - p)) < 0.15 * height for p, q in on_side)
    _, (right, _) = peg_outline.side_lines(contour, image_size=IMAGE_SIZE)
    # the found line is the image of the vertical edge: through both its true vertices
    # (the top one hidden by the finger, 50 px above the visible part)
    assert np.abs(right.distance(np.array([top, bottom]))).max() < 0.6


@pytest.fixture(scope="module")
def plane(task):
    """The opening's plane in the right view, from the episode's start frame (as the
    tracker measures it)."""
    import sim.world as sw

    with sw.open_world(task, seed=1589420220, trial=3) as w:
        start = w.render("right")
    m = segment_object(start, "hole", task.perception)
    return start_plane(task, start, m.inner[0], m.outer)


@pytest.mark.parametrize("frame", sorted(TRUE_RIGHT_EDGE))
def test_the_peg_point_is_measured(task, plane, frame):
    """The tracker's fit (projective, in the opening's plane) on the frames it lost."""
    assert plane is not None and plane.homography is not None
    geo = peg_geometry(_contour(task, frame), "hexagon", plane=plane, image_size=IMAGE_SIZE)
    err = geo.points["peg_bottom_center"] - np.array(TRUE_PEG_POINT[frame])
    assert np.hypot(*err) < 0.3


def test_a_chord_across_the_corner_is_not_a_straight_run(task):
    contour = _contour(task, 198)
    bottom = np.array(TRUE_RIGHT_EDGE[198][1])
    edges = _hull_edges(contour)

    def run_length(p, q) -> float:
        run = straight_run(contour, p, q)
        return 0.0 if run is None else float(np.hypot(*(run[1] - run[0])))

    # the short hull edge that cuts the true bottom-right vertex (~1 px outside it)
    chord = [
        (i, p, q) for i, (p, q) in enumerate(edges)
        if p[1] < bottom[1] < q[1] and np.hypot(*(q - p)) < 15
    ]  # fmt: skip
    assert len(chord) == 1
    i, p, q = chord[0]
    assert run_length(p, q) < np.hypot(*(q - p))  # not on the contour: its run is short
    # the side edge above it is: its run reaches past the hull edge, down to the vertex
    p0, q0 = edges[i - 1]
    assert np.allclose(q0, p)
    run = straight_run(contour, p0, q0)
    assert run is not None and run_length(p0, q0) > np.hypot(*(q0 - p0)) + 5
    assert np.hypot(*(run[1] - bottom)) < 2.0
