"""The semantic points near the rim, on real rendered frames, against the true projections
of their 3D points (the peg hovering where alignment ends, the lights dimmed and
brightened). A round opening's and a cylinder's bottom-face centre are the poles of the
horizon, not the ellipse centres: the ellipse centres sit 0.3-0.5 px below the true
centres' images (perspective), which the first build's points inherited."""

import numpy as np
import pytest

from qpservo.task.spec import Task
from qpservo.testing.rim_views import rim_view, tracked_points

sw = pytest.importorskip("sim.world")


@pytest.fixture(scope="module")
def cylinder_errors():
    """{(seed, light): {view: {'peg': (2,), 'hole': (2,)}}} tracked - true [px]."""
    task = Task.from_yaml("tasks/cylinder.yaml")
    out = {}
    for trial, seed in ((1, 1), (2, 2), (None, 501)):
        for light in (0.5, 1.6):
            with sw.open_world(task, seed=seed, trial=trial) as w:
                view = rim_view(w, light=light, seed=seed)
                pts = tracked_points(task, view)
            out[seed, light] = {
                v: {
                    "peg": pts[v]["peg"] - view.peg_px[v],
                    "hole": pts[v]["hole"] - view.hole_px[v],
                }
                for v in ("left", "right")
            }
    return out


@pytest.mark.parametrize("obj", ["peg", "hole"])
def test_cylinder_points_unbiased_near_the_rim(cylinder_errors, obj):
    errs = np.array([e[v][obj] for e in cylinder_errors.values() for v in e])  # (12, 2)
    # the vertical bias the ellipse centre had (+0.3..0.5 px) is gone ...
    assert abs(errs[:, 1].mean()) < 0.2, errs.round(2)
    # ... and every view's point is within 0.35 px of its true projection
    assert np.hypot(*errs.T).max() < 0.35, errs.round(2)


@pytest.mark.parametrize("pair", ["square", "hexagon"])
def test_polygon_peg_point_near_the_rim_within_a_quarter_pixel(pair):
    task = Task.from_yaml(f"tasks/{pair}.yaml")
    with sw.open_world(task, seed=2, trial=2) as w:
        view = rim_view(w, light=0.5, seed=2)
        pts = tracked_points(task, view)
    for v in ("left", "right"):
        assert np.hypot(*(pts[v]["peg"] - view.peg_px[v])) < 0.25


def test_polygonal_hole_point_from_the_whole_rim():
    """The start frame's hexagonal opening (the point the loop holds): the centre's image
    under the rim's fitted homography, within 0.25 px (the corners' diagonals: 0.39 px in
    the left view of seed 9002)."""
    from qpservo.perception.observe import observe

    task = Task.from_yaml("tasks/hexagon.yaml")
    for trial, seed in ((None, 9002), (None, 9005), (1, 1)):
        with sw.open_world(task, seed=seed, trial=trial) as w:
            obs = observe(task, dict(zip(("left", "right"), w.capture(), strict=True)))
            truth = w.truth()
        for v in ("left", "right"):
            err = obs[v].semantic["hole"]["hole_top_center"] - truth.hole_px[v]
            assert np.hypot(*err) < 0.25, (seed, v, err)
