"""An occluded quarter whose occluder's own edge runs just outside a hidden template edge
(shape_match.conflict): the coarse-to-fine fit reaches level 0 on a compromise that eq. 2
prefers; the level-0 conflict test must recover the true pose. The two frames are the
synthetic benchmark's (benchmarks/match_bench.py): the bracket matched 1.10 px off and the
anisotropic ring 0.89 px off before it."""

from __future__ import annotations

import numpy as np
import pytest

from qpservo.perception.shape_match import ShapeModel
from qpservo.perception.shape_match.conflict import MIN_RUN, conflicting_runs
from qpservo.testing.shapes import Lighting, Pose, bracket, coverage, render, ring

C0 = np.array([130.0, 125.0])  # where the template is drawn in its 260 x 250 mask
OCCLUDED = Lighting(occlusion=0.25)


def _model(shape) -> ShapeModel:
    return ShapeModel.from_mask(coverage(shape, Pose(*C0), (260, 250)))


@pytest.mark.parametrize(
    ("shape", "pose", "seed"),
    [  # the patch's edge 3.2 px beyond the bracket's hidden arm end: was 1.10 px, scale 3 % off
        (bracket(), Pose(368.90858, 297.79856, 87.977061, 1.1055628, 0.8916795), 6),
        # its edge tangent to the ring's hidden outer arc: was 0.89 px, scale 1.4 % off
        (ring(), Pose(390.03202, 271.56233, 154.65896, 1.1120441, 0.8906563), 4),
    ],
)
def test_an_occluded_quarter_matches_within_a_tenth_of_a_pixel(shape, pose, seed):
    model = _model(shape)
    img = render(shape, pose, size=(640, 480), lighting=OCCLUDED, seed=seed)
    (m,) = model.find(img, min_score=0.5)
    truth = pose.apply((model.ref - C0)[None])[0]
    err = float(np.hypot(m.x - truth[0], m.y - truth[1]))
    assert err < 0.1, f"{shape.name}: {err:.3f} px off"
    if m.angle_deg is not None:  # the bracket: its own scales (the ring: its ellipse's axes)
        assert abs(m.scale_x / pose.scale_x - 1) < 2e-3
        assert abs(m.scale_y / pose.scale_y - 1) < 2e-3
        assert abs((m.angle_deg - pose.angle_deg + 180) % 360 - 180) < 0.1


def test_conflicting_runs_are_contiguous_one_sided_and_wrap_around():
    n = 40
    e = np.zeros(2 * n)
    e[:5] = e[n - 5 : n] = 1.0  # contour 0: one run across its start (10 points)
    e[n + 10 : n + 19] = -0.8  # contour 1: a run of 9 on the other side ...
    e[n + 19 : n + 30] = 0.8  # ... then one of 11 on this side (a sign change splits)
    e[n + 35 : n + 35 + MIN_RUN - 1] = 2.0  # too short
    ok = np.ones(2 * n, bool)
    contour = np.repeat([0, 1], n)
    runs = conflicting_runs(e, ok, contour)
    assert [len(r) for r in runs] == [11, 10, 9]
    assert set(runs[1]) == {*range(5), *range(n - 5, n)}
    ok[n + 19] = False  # an invalid point ends a run
    assert [len(r) for r in conflicting_runs(e, ok, contour)] == [10, 10, 9]
    assert conflicting_runs(np.full(2 * n, 0.4), ok, contour) == []  # within CONFLICT_PX
