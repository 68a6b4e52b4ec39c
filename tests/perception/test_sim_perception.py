"""Perception on the simulated world's renders, scored against MuJoCo's exact
segmentation render (so perception is measured, not the definition of the points).

Renders are few (once per pair, trial and lighting, module-scoped); the full sweep
and the timings are in benchmarks/perception_bench.py.
"""

import numpy as np
import pytest

sim_world = pytest.importorskip("sim.world")

from simrun import servo_frames  # noqa: E402

from qpservo.perception.observe import observe  # noqa: E402
from qpservo.perception.segmentation import contours_of, iou  # noqa: E402
from qpservo.perception.semantic import hole_plane, hole_points, peg_points  # noqa: E402
from qpservo.perception.tracking import StereoTracker  # noqa: E402
from qpservo.selectors import GeometricSelector  # noqa: E402
from qpservo.task import Task  # noqa: E402

VIEWS = ("left", "right")
LIGHTS = (1.0, 0.55, 1.5)  # scale of every light's diffuse intensity


def exact_semantic(task, seg, size):
    """The same semantic points computed on the exact segmentation masks."""
    out = {}
    for v in VIEWS:
        outer, _ = contours_of(seg[v]["peg"])
        _, inner = contours_of(seg[v]["hole"])
        q = hole_plane(inner[0], task.hole.shape)
        peg = peg_points(outer, task.peg.shape, plane=q, image_size=size)["peg_bottom_center"]
        hole = hole_points(inner, task.hole.shape)["hole_top_center"]
        out[v] = (peg, hole)
    return out


@pytest.fixture(scope="module")
def renders():
    data = []
    for name in ("cylinder", "square", "hexagon"):
        task = Task.from_yaml(f"tasks/{name}.yaml")
        for trial in (1, 2, 3):
            w = sim_world.open_world(task, seed=trial, trial=trial)
            seg = {v: w.segmentation(v) for v in VIEWS}
            base = w.model.light_diffuse.copy()
            for light in LIGHTS:
                w.model.light_diffuse[:] = base * light
                images = dict(zip(VIEWS, w.capture(), strict=True))
                data.append((name, trial, light, task, images, seg, w.truth()))
            w.model.light_diffuse[:] = base
    return data


def test_segmentation_iou_above_095(renders):
    worst = 1.0
    for name, trial, light, task, images, seg, _ in renders:
        obs = observe(task, images)
        for v in VIEWS:
            for o in ("peg", "hole"):
                j = iou(obs[v].masks[o].mask, seg[v][o])
                worst = min(worst, j)
                assert j > 0.95, (name, trial, light, v, o, j)
    assert worst > 0.95


def test_geometric_choice_within_2px_of_the_exact_semantic_point(renders):
    errs = []
    for name, trial, light, task, images, seg, truth in renders:
        sel = GeometricSelector().select(task, images)
        ref = exact_semantic(task, seg, images["left"].shape[1::-1])
        for v in VIEWS:
            assert sel.peg[v].chosen.semantic == "peg_bottom_center"
            assert sel.hole[v].chosen.semantic == "hole_top_center"
            assert "bottom face" in sel.peg[v].chosen.description
            for k, o in enumerate(("peg", "hole")):
                e = float(np.hypot(*(sel.point(o, v) - ref[v][k])))
                errs.append(e)
                assert e < 2.0, (name, trial, light, v, o, e)
            # and near the true projections of the 3D points (the definition's bias)
            assert np.hypot(*(sel.point("hole", v) - truth.hole_px[v])) < 1.0
            assert np.hypot(*(sel.point("peg", v) - truth.peg_px[v])) < 2.5
    assert np.median(errs) < 0.6


def test_reanchoring_over_a_10s_servo_run():
    task = Task.from_yaml("tasks/cylinder.yaml")
    w = sim_world.open_world(task, seed=1, trial=1)
    images = dict(zip(VIEWS, w.capture(), strict=True))
    obs = observe(task, images)
    sel = GeometricSelector().select(task, None, observation=obs)
    planes = {v: obs[v].plane for v in VIEWS}
    tr = StereoTracker(task, sel, images, mode="reanchor", planes=planes)
    errs, moved = [], []
    for _k, images, seg, truth in servo_frames(w, 10.0, seg_every=10):
        tr.update(images)
        if seg is None:
            continue
        ref = exact_semantic(task, seg, (640, 480))
        for v in VIEWS:
            errs.append(float(np.hypot(*(tr.uv[v]["peg"] - ref[v][0]))))
            moved.append(float(np.hypot(*(truth.peg_px[v] - sel.point("peg", v)))))
    assert max(moved) > 50, "the peg moved across the image"
    errs = np.array(errs)
    assert np.median(errs) < 0.5 and np.percentile(errs, 90) < 0.8 and errs.max() < 1.5, errs
