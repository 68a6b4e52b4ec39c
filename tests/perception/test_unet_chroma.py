"""The peg's learned mask refined by chromaticity (``UNetSegmenter(chroma=("peg",))``, the
stereo loop's setting): on rendered start views (MuJoCo, seed 0, 640x480) the network's
dark-grey pixels along the fingers and under the peg go, so the mask is closer to the
exact segmentation than the RGB refinement's, and the peg point is found and near its
true projection in every view."""

import numpy as np
import pytest

from qpservo.perception.observe import observe
from qpservo.perception.segmentation import clean_mask, iou, largest_component, unet_segmenter
from qpservo.perception.semantic import PEG_POINT
from qpservo.perception.unet import CHROMA, MODELS_DIR, UNetSegmenter
from qpservo.perception.unet_refine import chromaticity
from qpservo.task.spec import Task

PAIRS = ("cylinder", "square", "hexagon")


@pytest.fixture(scope="module")
def views():
    """[(task, {view: image}, {view: true peg mask}, {view: true peg point})], trial 3
    (the trial where the RGB refinement's worst view is: hexagon right, IoU 0.905)."""
    import sim.world as sw

    out = []
    for pair in PAIRS:
        task = Task.from_yaml(f"tasks/{pair}.yaml")
        with sw.open_world(task, seed=0, trial=3) as w:
            images = dict(zip(("left", "right"), w.capture(), strict=True))
            masks = {v: w.segmentation(v)["peg"] for v in images}
            out.append((task, images, masks, dict(w.truth().peg_px)))
    return out


def _peg(seg: UNetSegmenter, image: np.ndarray) -> np.ndarray:
    raw = seg.segment(image)["peg"].astype(np.uint8) * 255
    return largest_component(clean_mask(raw, kernel_px=3))[0]


def test_chromaticity_is_brightness_free():
    """A colour and the same colour at a third of the brightness map to one point; grey
    is (100, 100, 100); a pixel darker than the floor is scaled as if at the floor."""
    img = np.array([[[30, 150, 60], [10, 50, 20], [80, 80, 80], [3, 3, 3]]], np.uint8)
    c = chromaticity(img)
    np.testing.assert_allclose(c[0, 0], c[0, 1], rtol=1e-6)
    np.testing.assert_allclose(c[0, 2], [100.0, 100.0, 100.0], rtol=1e-6)
    np.testing.assert_allclose(c[0, 3], [30.0, 30.0, 30.0], rtol=1e-6)


def test_loop_segmenter_refines_the_peg_by_chromaticity():
    assert CHROMA["stereo"] == ("peg",)
    assert unet_segmenter(None).chroma == ("peg",)


def test_peg_masks_closer_to_the_truth(views):
    """Peg IoU against the segmentation render over the 6 views: >= 0.975 in each with
    chromaticity (measured 0.979-0.993), a higher mean and a worst view higher by 0.05
    than with RGB (0.905-0.989). Over the 18 start views of trials 1-3 the brightness-
    weighted unmixing raised the mean 0.985 -> 0.990 and the worst 0.978 -> 0.979; this
    trial's cylinder right view went 0.984 -> 0.979."""
    path = MODELS_DIR / "unet_stereo.onnx"
    rgb, chroma = UNetSegmenter(path), UNetSegmenter(path, chroma=("peg",))
    got = {"rgb": [], "chroma": []}
    for _, images, truth, _ in views:
        for v, im in images.items():
            got["chroma"].append(iou(_peg(chroma, im), truth[v]))
            got["rgb"].append(iou(_peg(rgb, im), truth[v]))
    a, b = np.array(got["chroma"]), np.array(got["rgb"])
    assert a.min() >= 0.975, got
    assert a.mean() > b.mean() and a.min() > b.min() + 0.05, got


def test_peg_point_found_in_every_start_view(views):
    """``perception.segmenter: unet``: the peg point of every view within 1.5 px of its
    true projection (measured 0.19-1.06 px; HSV 0.15-1.24 px). With the RGB refinement the
    hexagon's right view had no peg point ("does not fit a polygon")."""
    for task, images, _, truth in views:
        st = task.perception.model_copy(update={"segmenter": "unet"})
        obs = observe(task.model_copy(update={"perception": st}), images)
        for v in images:
            p = obs[v].semantic["peg"][PEG_POINT]
            assert np.hypot(*(p - truth[v])) < 1.5, (task.name, v)


def _peg_point_near_rim(seg: UNetSegmenter, task: Task, view) -> dict:
    """{side: peg point (2,) or None} of a rim view, measured as the tracker re-anchors it
    (``measure_semantic`` with the start frame's rim and plane) on ``seg``'s masks."""
    from qpservo.perception.measure import measure_semantic
    from qpservo.perception.points import SemanticError
    from qpservo.perception.segmentation import SegmentationError, segment_object
    from qpservo.perception.tracking import start_plane

    st = task.perception.model_copy(update={"segmenter": "unet"})
    task = task.model_copy(update={"perception": st})
    out = {}
    for v in ("left", "right"):
        masks = {
            k: {n: m.astype(np.uint8) * 255 for n, m in seg.segment(im[v]).items()}
            for k, im in (("start", view.start_images), ("now", view.images))
        }
        hole = segment_object(view.start_images[v], "hole", st, raw=masks["start"]["hole"])
        rim = hole.inner[0]
        plane = start_plane(task, view.start_images[v], rim, hole.outer, raw=masks["start"])
        try:
            out[v] = measure_semantic(
                view.images[v], "peg", task, plane=plane, rim=rim, raw=masks["now"]
            )
        except (SegmentationError, SemanticError):
            out[v] = None
    return out


@pytest.mark.parametrize("pair", ["square", "hexagon"])
def test_third_colour_test_keeps_the_peg_above_the_opening(pair):
    """The peg 5 px above the rim (``rim_view``, trial 1): the black of the opening under
    it is neither peg green nor fixture red. With the third-colour test (the loop's
    segmenter) the peg point is within 1 px of its true projection in both views
    (measured 0.10-0.16 px); without it (``max_residual=None``) some view has no peg point
    ("bottom edge hidden by the fixture", "does not fit a polygon") or one > 2 px off."""
    import sim.world as sw
    from qpservo.testing.rim_views import rim_view

    task = Task.from_yaml(f"tasks/{pair}.yaml")
    with sw.open_world(task, seed=0, trial=1) as w:
        view = rim_view(w, hover_px=5.0, seed=0)
    path = MODELS_DIR / "unet_stereo.onnx"
    with_test = _peg_point_near_rim(unet_segmenter(None), task, view)
    without = _peg_point_near_rim(UNetSegmenter(path, chroma=("peg",)), task, view)
    for v, p in with_test.items():
        assert p is not None and np.hypot(*(p - view.peg_px[v])) < 1.0, (v, p)
    off = [p is None or np.hypot(*(p - view.peg_px[v])) > 2.0 for v, p in without.items()]
    assert any(off), without
