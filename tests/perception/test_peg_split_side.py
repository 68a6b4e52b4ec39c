"""A learned mask's peg side split in two by a pixel step, and the fitted peg point kept
inside the peg's silhouette.

Rendered: square trial 3 rep 1 (seed 1439842025, calibrated), the right view where the
U-Net bench with ``unet.BY_AREA`` on stopped: the peg seen almost face-on with its
narrow right side face, a finger hiding that face's top. A shadow pixel column labelled
peg along part of the side face splits its right silhouette edge into two hull edges,
each shorter than the side-length test; the only long right candidate left was the front
face's edge above the finger's, and the bottom-outline fit extrapolated the peg point
200 px below the peg, for 46 frames (the robot stopped, so the frame stayed). The true
image of the bottom face's centre there is (346.19, 183.70) px (projected by the world)."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from qpservo.perception import peg_outline
from qpservo.perception.measure import measure_semantic
from qpservo.perception.peg import check_inside
from qpservo.perception.points import SemanticError
from qpservo.perception.segmentation import learned_masks
from qpservo.task.spec import Task

DATA = Path(__file__).parent / "data"
TRUE_PEG_POINT = np.array([346.19, 183.70])


@pytest.fixture(scope="module")
def frame():
    task = Task.from_yaml(Path(__file__).parents[2] / "tasks" / "square.yaml")
    task = task.model_copy(
        update={"perception": task.perception.model_copy(update={"segmenter": "unet"})}
    )
    img = cv2.cvtColor(cv2.imread(str(DATA / "square_t3r1_right_60.png")), cv2.COLOR_BGR2RGB)
    return task, img, learned_masks(img, task.perception)


def _right_low(task, img, raw) -> np.ndarray:
    from qpservo.perception.segmentation import segment_object

    contour = segment_object(img, "peg", task.perception, raw=raw["peg"]).outer
    (_, _), (_, right_low) = peg_outline.side_lines(
        contour, image_size=(640, 480), bridge_dents=True
    )
    return right_low


def test_the_split_side_is_the_right_side_and_the_point_is_the_true_one(frame, monkeypatch):
    task, img, raw = frame
    # the side face's edge, down to the bottom outline (the peg's bottom is at v ~ 197)
    assert _right_low(task, img, raw)[1] > 165.0
    uv = measure_semantic(img, "peg", task, raw=raw)
    assert np.hypot(*(uv - TRUE_PEG_POINT)) < 1.5, uv

    monkeypatch.setattr(peg_outline, "split_side", lambda *a, **k: None)
    assert _right_low(task, img, raw)[1] < 140.0  # the front face's edge above the finger
    with pytest.raises(SemanticError, match="outside the peg's silhouette"):
        measure_semantic(img, "peg", task, raw=raw)


def test_a_peg_point_off_the_silhouette_is_a_failed_fit():
    """The hull check on a 60 x 100 px silhouette: inside and within the tolerance
    (10 % of the width, 6 px) it passes; farther out it raises, saying by how much."""
    u = np.linspace(300, 360, 61)
    v = np.linspace(100, 200, 101)
    outline = np.vstack(
        [
            np.column_stack([u, np.full_like(u, 100)]),
            np.column_stack([np.full_like(v, 360), v]),
            np.column_stack([u[::-1], np.full_like(u, 200)]),
            np.column_stack([np.full_like(v, 300), v[::-1]]),
        ]
    )
    for ok in ((330, 150), (330, 199), (330, 205.5), (295, 150)):
        check_inside(np.array(ok, float), outline)
    for bad in ((330, 207), (330, 400), (290, 150)):
        with pytest.raises(SemanticError, match=r"px outside the peg's silhouette"):
            check_inside(np.array(bad, float), outline)
