"""Perception on the simulated world's renders, scored against MuJoCo's exact
segmentation render (so perception is measured, not the definition of the points).

Renders are few (once per pair, trial and lighting, module-scoped); the full sweep
and the timings are in benchmarks/perception_bench.py.
"""

import numpy as np
import pytest

sim_world = pytest.importorskip("sim.world")

from qpservo.perception.observe import observe  # noqa: E402
from qpservo.perception.segmentation import iou  # noqa: E402
from qpservo.perception.tracking import StereoTracker  # noqa: E402
from qpservo.selectors import GeometricSelector  # noqa: E402
from qpservo.task.spec import Task  # noqa: E402
from qpservo.testing.simrun import exact_planes, exact_semantic, servo_frames  # noqa: E402

VIEWS = ("left", "right")
LIGHTS = (1.0, 0.55, 1.5)  # scale of every light's diffuse intensity


@pytest.fixture(scope="module")
def renders():
    data = []
    for name in ("cylinder", "square", "hexagon"):
        task = Task.from_yaml(f"tasks/{name}.yaml")
        for trial in (1, 2, 3):
            w = sim_world.open_world(task, seed=trial, trial=trial)
            seg = {v: w.segmentation(v) for v in VIEWS}
            fine = {v: w.segmentation(v, supersample=4) for v in VIEWS}
            base = w.model.light_diffuse.copy()
            for light in LIGHTS:
                w.model.light_diffuse[:] = base * light
                images = dict(zip(VIEWS, w.capture(), strict=True))
                data.append((name, trial, light, task, images, seg, fine, w.truth()))
            w.model.light_diffuse[:] = base
    return data


def test_segmentation_iou_above_095(renders):
    worst = 1.0
    for name, trial, light, task, images, seg, _, _ in renders:
        obs = observe(task, images)
        for v in VIEWS:
            for o in ("peg", "hole"):
                j = iou(obs[v].masks[o].mask, seg[v][o])
                worst = min(worst, j)
                assert j > 0.95, (name, trial, light, v, o, j)
    assert worst > 0.95


def test_geometric_choice_within_2px_of_the_exact_semantic_point(renders):
    errs = []
    for name, trial, light, task, images, _, fine, truth in renders:
        sel = GeometricSelector().select(task, images)
        ref = exact_semantic(task, fine, images["left"].shape[1::-1], supersample=4)
        for v in VIEWS:
            assert sel.peg[v].chosen.semantic == "peg_bottom_center"
            assert sel.hole[v].chosen.semantic == "hole_top_center"
            assert "bottom face" in sel.peg[v].chosen.description
            for o in ("peg", "hole"):
                e = float(np.hypot(*(sel.point(o, v) - ref[v][o])))
                errs.append(e)
                assert e < 2.0, (name, trial, light, v, o, e)
            # and near the true projections of the 3D points (the definition's bias)
            assert np.hypot(*(sel.point("hole", v) - truth.hole_px[v])) < 1.0
            assert np.hypot(*(sel.point("peg", v) - truth.peg_px[v])) < 2.5
    assert np.median(errs) < 0.6


# the bound: re-anchored tracking within 0.5 px of the exact (4x) render's point
# on every frame (benchmarks/perception_bench.py measures 0.44 / 0.42 / 0.36 px)
REANCHOR_MAX_PX = 0.5


@pytest.mark.parametrize("name", ["cylinder", "square", "hexagon"])
def test_reanchoring_over_a_10s_servo_run(name):
    task = Task.from_yaml(f"tasks/{name}.yaml")
    w = sim_world.open_world(task, seed=1, trial=1)
    images = dict(zip(VIEWS, w.capture(), strict=True))
    obs = observe(task, images)
    sel = GeometricSelector().select(task, None, observation=obs)
    planes = {v: obs[v].plane for v in VIEWS}
    tr = StereoTracker(task, sel, images, mode="reanchor", planes=planes)
    ref_planes = exact_planes(
        task, {v: w.segmentation(v, supersample=4) for v in VIEWS}, supersample=4
    )
    errs, moved = [], []
    for _k, images, seg, truth in servo_frames(w, 10.0, seg_every=10, supersample=4):
        tr.update(images)
        if seg is None:
            continue
        ref = exact_semantic(task, seg, (640, 480), supersample=4, planes=ref_planes)
        for v in VIEWS:
            errs.append(float(np.hypot(*(tr.uv[v]["peg"] - ref[v]["peg"]))))
            moved.append(float(np.hypot(*(truth.peg_px[v] - sel.point("peg", v)))))
    assert max(moved) > 50, "the peg moved across the image"
    errs = np.array(errs)
    assert np.median(errs) < 0.3 and errs.max() < REANCHOR_MAX_PX, errs
