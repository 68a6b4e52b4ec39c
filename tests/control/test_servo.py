"""StereoServo tick: API behaviour, the law at the goal, infeasible ticks through the API."""

import numpy as np
import pytest

from qpservo.control import Goal, StereoServo, laws
from qpservo.model.camera import project
from qpservo.model.point_mass import PointMassModel
from qpservo.qp import InfeasibleTick
from qpservo.settings.controller import ControllerSettings
from qpservo.testing import kinsim

SIDES = ("left", "right")


def scene():
    sc = kinsim.make_scene(0)
    Mt = {s: sc.cams[s].M for s in SIDES}
    return sc, Mt


def test_zero_velocity_at_goal_and_law_matches_module_function():
    sc, Mt = scene()
    servo = StereoServo(
        PointMassModel(), Mt["left"], Mt["right"], ControllerSettings(estimator={"method": "none"})
    )
    y = {s: project(Mt[s], sc.p0) for s in SIDES}
    yh = {s: project(Mt[s], sc.hole) for s in SIDES}
    qd, rec = servo.tick(sc.p0, y, yh, Goal(y), 1 / 30)
    np.testing.assert_allclose(qd, 0.0, atol=1e-9)
    target = {s: project(Mt[s], sc.approach) for s in SIDES}
    qd, rec = servo.tick(sc.p0, y, yh, Goal(target), 1 / 30)
    metric = laws.gauss_newton_metric(Mt, y, sc.p0)
    v = laws.adaptive_stereo(Mt, y, target, np.eye(2), metric=metric)
    np.testing.assert_allclose(rec.qd_nom, v, rtol=1e-5)  # DLS damping 1e-6
    # with the true matrices the step points at the target in 3-D
    d = sc.approach - sc.p0
    assert v @ d / (np.linalg.norm(v) * np.linalg.norm(d)) > 0.99


def test_infeasible_relation_is_reported_and_stop_policy_stops():
    sc, Mt = scene()
    y = {s: project(Mt[s], sc.p0) for s in SIDES}
    yh = {s: project(Mt[s], sc.hole) for s in SIDES}
    # v_peg_l <= v_hole_l - 100 and v_peg_l >= v_hole_l - 50: an empty region
    A = np.zeros((2, 8))
    A[0, 1], A[0, 3] = 1, -1
    A[1, 1], A[1, 3] = -1, 1
    b = np.array([-100.0, 50.0])
    for policy in ("stop", "least_violating", "raise"):
        servo = StereoServo(
            PointMassModel(),
            sc.nominal["left"].M,
            sc.nominal["right"].M,
            ControllerSettings(on_infeasible=policy),
        )
        if policy == "raise":
            with pytest.raises(InfeasibleTick, match="relation") as exc:
                servo.tick(sc.p0, y, yh, Goal(y, A, b), 1 / 30)
            assert exc.value.problem.G.shape[0] > 0
            continue
        qd, rec = servo.tick(sc.p0, y, yh, Goal(y, A, b), 1 / 30)
        assert rec.status == "infeasible"
        assert any(k.startswith("relation") for k in rec.slack_px)
        assert rec.max_slack > 0
        assert any(v.startswith("relation") for v in rec.violated)
        if policy == "stop":
            np.testing.assert_array_equal(qd, 0.0)
        else:
            assert np.linalg.norm(qd) > 0


def test_bad_inputs_are_clear_errors():
    sc, Mt = scene()
    with pytest.raises(ValueError, match="M_true"):
        StereoServo(PointMassModel(), Mt["left"], Mt["right"], ControllerSettings(law="calibrated"))
    servo = StereoServo(PointMassModel(), Mt["left"], Mt["right"])
    y = {"left": project(Mt["left"], sc.p0)}
    with pytest.raises(ValueError, match="right view"):
        servo.tick(sc.p0, y, y, Goal(y), 1 / 30)
    with pytest.raises(ValueError, match="dt"):
        servo.tick(sc.p0, y, y, Goal(y), 0.0)


def test_record_has_depth_estimate_and_timings():
    sc, Mt = scene()
    servo = StereoServo(PointMassModel(), Mt["left"], Mt["right"])
    y = {s: project(Mt[s], sc.p0) for s in SIDES}
    yh = {s: project(Mt[s], sc.hole) for s in SIDES}
    _, rec = servo.tick(sc.p0, y, yh, Goal({s: project(Mt[s], sc.approach) for s in SIDES}), 1 / 30)
    for s in SIDES:
        true_depth = (sc.cams[s].R @ sc.p0 + sc.cams[s].t)[2]
        assert rec.depth_m[s] == pytest.approx(true_depth, rel=1e-6)
    assert 0 < rec.solve_time_s <= rec.tick_time_s
    assert servo.last_problem is not None and servo.last_problem.G.shape[1] == 3
