"""With ``perception.segmenter: unet`` the tracker re-anchors on the U-Net's masks (it used
the HSV thresholds every frame before): a rendered start pair (MuJoCo, hexagon trial 1),
the geometric selection, one tracker update."""

import numpy as np
import pytest

from qpservo.perception.observe import observe
from qpservo.perception.segmentation import learned_masks
from qpservo.perception.tracking import StereoTracker, measure_semantic
from qpservo.selectors import GeometricSelector
from qpservo.task.spec import Task

VIEWS = ("left", "right")


@pytest.fixture(scope="module")
def scene():
    import sim.world as sw

    task = Task.from_yaml("tasks/hexagon.yaml")
    with sw.open_world(task, seed=0, trial=1) as w:
        images = dict(zip(VIEWS, w.capture(), strict=True))
    return task, images


def _with(task, segmenter):
    return task.model_copy(
        update={"perception": task.perception.model_copy(update={"segmenter": segmenter})}
    )


def test_the_tracker_re_anchors_on_the_learned_masks(scene):
    task, images = scene
    unet = _with(task, "unet")
    obs = observe(unet, images)
    sel = GeometricSelector().select(unet, None, observation=obs)
    tr = StereoTracker(unet, sel, images)
    st = tr.update(images)
    for v in VIEWS:
        assert st[v]["peg"].status == "reanchored"
        kw = dict(plane=tr.planes[v], rim=tr.rims[v])
        by_unet = measure_semantic(
            images[v], "peg", unet, raw=learned_masks(images[v], unet.perception), **kw
        )
        by_hsv = measure_semantic(images[v], "peg", _with(task, "hsv"), **kw)
        np.testing.assert_allclose(tr.uv[v]["peg"], by_unet, atol=1e-3)
        assert np.hypot(*(by_unet - by_hsv)) > 1e-3  # the two masks give other points


def test_hsv_tracking_computes_no_learned_masks(scene):
    task, images = scene
    assert learned_masks(images["left"], task.perception) is None
