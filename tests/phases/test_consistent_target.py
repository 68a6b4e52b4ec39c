"""The alignment target "30 px above the hole in each view" has no 3-D point in general;
the true SSE is measured against the true cameras' reprojection of the 3-D point that best
explains it (``targets.stereo_consistent``), the literal figure kept beside it."""

import numpy as np
import pytest

from qpservo.control.goal import Goal
from qpservo.interfaces import Truth
from qpservo.model.camera import look_at, project, triangulate
from qpservo.phases import PhaseSpec
from qpservo.phases.targets import equality_target, stereo_consistent
from qpservo.run.metrics import EpisodeMetrics

relations = pytest.importorskip("relations")
SIDES = ("left", "right")


def _cameras(toe_deg: float) -> dict[str, np.ndarray]:
    """A converging stereo pair 0.5 m from the hole, 0.16 m baseline, the right camera
    aimed ``toe_deg`` further down (a different vertical scale per view)."""
    hole = np.zeros(3)
    out = {}
    for s, x, dz in (("left", -0.08, 0.0), ("right", 0.08, np.tan(np.radians(toe_deg)) * 0.5)):
        out[s] = look_at(np.array([x, -0.35, 0.35]), hole + [0, 0, -dz], f_px=700).M
    return out


def _alignment(hover: float) -> PhaseSpec:
    c = relations.compile("u_peg = u_hole and v_peg = v_hole - hover", {"hover": hover})
    return PhaseSpec.from_compiled("alignment", "alignment", c, tolerance_px=0.3, dwell_s=0.3)


def test_a_3d_point_pair_is_its_own_consistent_target():
    Ms = _cameras(3.0)
    X = np.array([0.01, -0.004, 0.03])
    t = np.concatenate([project(Ms[s], X) for s in SIDES])
    np.testing.assert_allclose(stereo_consistent(t, Ms), t, atol=1e-9)


def test_hover_in_pixels_has_no_3d_point_but_its_best_one_is_reachable():
    Ms = _cameras(6.0)
    hole = np.zeros(3)
    hp = {s: project(Ms[s], hole) for s in SIDES}
    spec = _alignment(30.0)
    literal = equality_target(spec, hp, hp)  # peg coordinates all fixed by the equalities
    cons = stereo_consistent(literal, Ms)
    # the closed form: the best 3-D point's reprojection misses the literal target
    resid = np.hypot(*(cons - literal).reshape(2, 2).T)
    assert resid.min() > 0.1, resid
    X = triangulate(Ms, {"left": cons[:2], "right": cons[2:]})
    np.testing.assert_allclose(np.concatenate([project(Ms[s], X) for s in SIDES]), cons, atol=1e-6)
    # the metric: a peg exactly at that point has zero true error, the literal one does not
    m = EpisodeMetrics()
    peg = {s: project(Ms[s], X) for s in SIDES}
    tr = Truth(0.0, X, hole, peg, hp, 0.0, -0.03, 0.0, 0.0, True, False, 0.0)
    m.log.t.append(0.0)
    m.log.err["left"].append(0.0)
    m.log.err["right"].append(0.0)
    m.score(tr, Goal(peg), spec, hp, true_projections=Ms)
    f = m.fields([])
    assert max(f["true_sse_px"].values()) < 1e-6
    np.testing.assert_allclose([f["true_sse_literal_px"][s] for s in SIDES], resid, rtol=1e-6)
    # without the true cameras the figure is the literal one
    m2 = EpisodeMetrics()
    m2.log.t.append(0.0)
    m2.log.err["left"].append(0.0)
    m2.log.err["right"].append(0.0)
    m2.score(tr, Goal(peg), spec, hp)
    assert m2.fields([])["true_sse_px"] == m2.fields([])["true_sse_literal_px"]
