"""The relation barrier keeps a point-mass stereo simulation inside the region, where the
nominal law alone leaves it."""

import numpy as np
import pytest

from qpservo.control import Goal, StereoServo
from qpservo.model.camera import project
from qpservo.model.point_mass import PointMassModel
from qpservo.settings.controller import ControllerSettings
from qpservo.testing import kinsim

SIDES = ("left", "right")


def simulate(seed, *, keep_rows: bool, ticks=240, dt=1 / 30):
    sc = kinsim.make_scene(seed)
    Mt = {s: sc.cams[s].M for s in SIDES}
    servo = StereoServo(
        PointMassModel(), sc.nominal["left"].M, sc.nominal["right"].M, ControllerSettings()
    )
    yh = {s: project(Mt[s], sc.hole) for s in SIDES}
    # target the alignment point, which lies OUTSIDE the approach region (below its boundary)
    y_star = {s: project(Mt[s], sc.align) for s in SIDES}
    goal = Goal(y_star, sc.A, sc.b) if keep_rows else Goal(y_star)
    p = sc.p0.copy()
    worst = np.inf
    rng = np.random.default_rng(seed)
    for _ in range(ticks):
        y = {s: project(Mt[s], p) + rng.normal(scale=0.1, size=2) for s in SIDES}
        qd, rec = servo.tick(p, y, yh, goal, dt)
        p = p + dt * qd
        s8 = np.concatenate([np.r_[project(Mt[s], p), yh[s]] for s in SIDES])
        worst = min(worst, float(np.min(sc.b - sc.A @ s8)))
    return worst, rec


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_barrier_holds_where_nominal_leaves(seed):
    worst_free, _ = simulate(seed, keep_rows=False)
    worst_kept, rec = simulate(seed, keep_rows=True)
    assert worst_free < -10.0  # the nominal law alone crosses the boundary by > 10 px
    assert worst_kept > -0.5  # with the barrier: never more than 0.5 px outside
    assert rec.status == "optimal"
    assert any(lab.startswith("relation") for lab in rec.active)  # stopped on the boundary
