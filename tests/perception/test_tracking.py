"""Tracking on synthetic sequences: LK checks, loss and re-acquisition, re-anchoring."""

import numpy as np
import pytest

from qpservo.perception.observe import observe
from qpservo.perception.segmentation import contours_of
from qpservo.perception.semantic import peg_points
from qpservo.perception.tracking import LKTracker, StereoTracker, to_gray
from qpservo.selectors import GeometricSelector
from qpservo.settings import PerceptionSettings
from qpservo.task.spec import Task
from qpservo.testing.synth import LEFT, RIGHT, Scene, render

TASK = Task.from_yaml("tasks/cylinder.yaml")


def frames(path):
    for xy, z in path:
        sc = Scene(peg_xy=xy, peg_bottom_z=z)
        out = {}
        for name, cam in (("left", LEFT), ("right", RIGHT)):
            out[name] = render(sc, cam, seed=len(out))
        yield {v: out[v][0] for v in out}, {v: out[v][1] for v in out}


def start(mode):
    (images, _), *_ = frames([((0.01, -0.005), 0.12)])
    obs = observe(TASK, images)
    sel = GeometricSelector().select(TASK, None, observation=obs)
    planes = {v: obs[v].plane for v in ("left", "right")}
    return StereoTracker(TASK, sel, images, mode=mode, planes=planes), obs


PATH = [((0.01 - 0.0008 * k, -0.005 + 0.0004 * k), 0.12 - 0.0015 * k) for k in range(1, 16)]


def test_lk_checks_reject_a_bad_track():
    img, _, _ = render(Scene(), LEFT)
    g = to_gray(img)
    lk = LKTracker(PerceptionSettings())
    pts = np.array([[330.0, 200.0], [5.0, 5.0]])
    new, ok, fb = lk.track(g, g, pts)
    assert ok[0] and np.allclose(new[0], pts[0], atol=0.05) and fb[0] < 0.05
    # a frame that has nothing in common with the last one: checks fail
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 255, g.shape, dtype=np.uint8)
    _, ok2, _ = lk.track(g, noise, pts)
    assert not ok2[0]


def test_reanchoring_follows_the_semantic_point_without_drift():
    tr, obs = start("reanchor")
    errs = []
    for images, exact in frames(PATH):
        st = tr.update(images)
        for v in ("left", "right"):
            assert st[v]["peg"].status in ("reanchored", "tracked", "carried")
            o, _ = contours_of(exact[v]["peg"])
            ref = peg_points(o, "cylinder", plane=obs[v].plane, image_size=(640, 480))
            errs.append(np.hypot(*(tr.uv[v]["peg"] - ref["peg_bottom_center"])))
    # both sides are binary-mask fits of a shallow arc: ~0.5 px of quantisation noise
    assert np.median(errs) < 0.75 and max(errs) < 1.5, errs
    assert tr.points()["left"].shape == (4,)


def test_plain_lk_reports_loss_and_reacquires_by_semantic_role():
    tr, obs = start("lk")
    path = PATH[:3] + [((0.06, 0.03), 0.10)] + PATH[3:5]  # a jump LK cannot follow
    statuses = []
    for images, _exact in frames(path):
        st = tr.update(images)
        statuses.append(st["left"]["peg"].status)
    assert "reacquired" in statuses, statuses
    assert tr.losses >= 1
    ref = observe(TASK, images)["left"].semantic["peg"]["peg_bottom_center"]
    assert np.hypot(*(tr.uv["left"]["peg"] - ref)) < 3.0  # back on the semantic point


def test_a_peg_inside_the_hole_is_not_re_anchored_on_the_rim():
    tr, _ = start("reanchor")
    # down over the hole, then 2 cm inside it
    path = [((0.01 * (1 - k / 12), -0.005 * (1 - k / 12)), 0.12 - 0.0075 * k) for k in range(13)]
    path += [((0.0, 0.0), 0.04), ((0.0, 0.0), 0.03), ((0.0, 0.0), 0.025)]
    states = []
    for images, _exact in frames(path):
        states.append(tr.update(images)["left"]["peg"])
    inside = states[-3:]
    assert all(s.status != "reanchored" for s in inside), [s.status for s in inside]
    assert "hidden by the fixture" in inside[-1].message
    assert states[0].status == "reanchored"


def test_unknown_mode_is_refused():
    with pytest.raises(ValueError, match="'lk' or 'reanchor'"):
        start("magic")
