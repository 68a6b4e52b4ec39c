"""The polygonal opening's corner test (``geometry.polygon_approx``) on learned masks:
a U-Net mask's chamfered corner must not fail the test where the HSV mask passes, and
what the test rejects (a round opening as a polygon, a hexagon as a square) it still
rejects. Rendered views of the start pose (MuJoCo), HSV and U-Net masks."""

import cv2
import numpy as np
import pytest

from qpservo.perception.geometry import (
    POLYGON_TOLERANCES,
    apply_homography,
    closed_polygon_vertices,
    polygon_approx,
    unit_polygon,
)
from qpservo.perception.segmentation import (
    contours_of,
    largest_component,
    segment,
    segment_object,
)
from qpservo.perception.semantic import SemanticError, hole_plane, hole_points, plane_homography
from qpservo.perception.unet import MODELS_DIR, UNetSegmenter
from qpservo.perception.unet_refine import refine_masks
from qpservo.task.spec import Task


def _views(shape: str, light: float):
    """{(segmenter, view): (pixel rim of mask | peg, masks)} and the true hole points."""
    import sim.world as sw

    task = Task.from_yaml(f"tasks/{shape}.yaml")
    with sw.open_world(task, seed=0, trial=1) as w:
        w.model.light_diffuse[:] = w.model.light_diffuse * light
        images = dict(zip(("left", "right"), w.capture(), strict=True))
        truth = dict(w.truth().hole_px)
    out = {}
    net = UNetSegmenter(MODELS_DIR / "unet_stereo.onnx", refine=False)
    for seg in ("hsv", "unet", "unet_w9"):
        st = task.perception.model_copy(update={"segmenter": seg.split("_")[0]})
        for v, im in images.items():
            if seg == "unet_w9":  # the refinement's colour window before issue 15c (9 px)
                ref = refine_masks(im, net.segment(im), band_px=3, window_px=9)
                m = {n: segment_object(im, n, st, raw=ref[n].astype(np.uint8) * 255) for n in ref}
            else:
                m = segment(im, st, view=v)
            both, _ = largest_component(((m["hole"].mask | m["peg"].mask) * 255).astype(np.uint8))
            out[seg, v] = (contours_of(both)[1][0], m)
    return out, truth


@pytest.fixture(scope="module")
def hexagon():
    return _views("hexagon", 1.0)


@pytest.fixture(scope="module")
def cylinder():
    return _views("cylinder", 1.0)


def _dp_only(rim: np.ndarray, n: int) -> np.ndarray | None:
    """The test before the thinning: Douglas-Peucker with exactly n vertices."""
    c32 = rim.astype(np.float32).reshape(-1, 1, 2)
    peri = cv2.arcLength(c32, True)
    for f in POLYGON_TOLERANCES:
        a = cv2.approxPolyDP(c32, f * peri / n * 2, True).reshape(-1, 2)
        if len(a) == n:
            return a.astype(float)
    return None


def test_learned_hexagon_opening_passes_where_hsv_does(hexagon):
    views, truth = hexagon
    for (seg, v), (rim, masks) in views.items():
        verts = closed_polygon_vertices(rim, 6)  # raised "not a 6-gon" for unet_w9/left
        assert verts.shape == (6, 2)
        plane = hole_plane(
            masks["hole"].inner[0], "hexagon", outer=masks["hole"].outer, occluder=masks["peg"].mask
        )
        pts = hole_points(
            masks["hole"].inner,
            "hexagon",
            occluder=masks["peg"].mask,
            mask=masks["hole"].mask,
            horizon=plane.horizon,
        )
        err = np.hypot(*(pts["hole_top_center"] - truth[v][:2]))
        assert err < 1.0, (seg, v, err)


def test_the_thinning_finds_the_corners_douglas_peucker_misses(hexagon):
    views, _ = hexagon
    missed = [k for k, (rim, _) in views.items() if _dp_only(rim, 6) is None]
    # this view's learned rim (the window of 9 px) has a corner cut off by a chamfer:
    # Douglas-Peucker gives 7-8 vertices at every tolerance
    assert ("unet_w9", "left") in missed
    for k, (rim, _) in views.items():
        a = polygon_approx(rim, 6)
        assert a is not None and len(a) == 6
        # the opening's corners through the whole rim's homography are the HSV rim's
        h, ref = (plane_homography(r, 6) for r in (rim, views["hsv", k[1]][0]))
        d = np.linalg.norm(
            apply_homography(h, unit_polygon(6))[:, None]
            - apply_homography(ref, unit_polygon(6))[None],
            axis=2,
        )
        assert d.min(axis=1).max() < 1.5, (k, d.min(axis=1))


def test_where_douglas_peucker_finds_the_polygon_nothing_changes(hexagon):
    for rim, _ in hexagon[0].values():
        ref = _dp_only(rim, 6)
        if ref is not None:
            np.testing.assert_array_equal(polygon_approx(rim, 6), ref)


def test_what_the_test_rejects_it_still_rejects(hexagon, cylinder):
    for rim, _ in cylinder[0].values():  # a round opening is no polygon
        for n in (4, 6):
            assert polygon_approx(rim, n) is None
            with pytest.raises(SemanticError, match=f"not a {n}-gon"):
                closed_polygon_vertices(rim, n)
    for rim, _ in hexagon[0].values():  # a hexagon is no square
        assert polygon_approx(rim, 4) is None
