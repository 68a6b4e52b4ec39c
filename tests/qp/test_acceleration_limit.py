"""The joint acceleration row: each command is within one tick's reach of the measured
joint velocity, so a leading-axis ``speedj`` robot reaches it within the tick and every
velocity it passes through on the way keeps the speed rows."""

import numpy as np
import pytest

from qpservo.qp import (
    CartesianSpeed,
    JointAccelerationLimit,
    JointVelocityLimit,
    TickContext,
    build,
    make_solver,
    solve,
    velocity_tracking,
)

DT = 1 / 30
A_MAX = 3.0
QD_MAX = np.full(6, 3.14)


def _ctx(J, qd_now):
    return TickContext(np.zeros(6), J, None, DT, qd_now=qd_now)


def test_bounds_are_one_tick_around_the_measured_velocity_inside_the_limits():
    row = JointAccelerationLimit(A_MAX, QD_MAX, margin=1.0)
    qd = np.array([0.0, 1.0, -3.14, 3.2, 0.05, -0.05])
    b = row.rows(_ctx(np.eye(3, 6), qd))
    step = A_MAX * DT
    lower = [-step, 1 - step, -3.14, 3.14 - step, 0.05 - step, -0.05 - step]
    upper = [step, 1 + step, -3.14 + step, 3.14, 0.05 + step, -0.05 + step]
    np.testing.assert_allclose(b.lower, lower)
    np.testing.assert_allclose(b.upper, upper)
    assert np.all(b.lower <= b.upper)  # a measured speed past the limit still gives a box
    assert row.rows(_ctx(np.eye(3, 6), None)) is None  # no measurement: inactive


@pytest.mark.parametrize(
    "args, match",
    [((0.0, QD_MAX), "positive"), ((np.inf, QD_MAX), "finite"), ((3.0, QD_MAX, 0.0), "margin")],
)
def test_bad_limits_are_refused(args, match):
    a, qd_max, *margin = args
    with pytest.raises(ValueError, match=match):
        JointAccelerationLimit(a, qd_max, **({"margin": margin[0]} if margin else {}))


def test_a_measured_velocity_of_the_wrong_shape_is_refused():
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        JointAccelerationLimit(A_MAX, QD_MAX).rows(_ctx(np.eye(3, 6), np.zeros(3)))


def _speedj(qd_ref, qd_cmd, dt, a_max, substeps):
    """A leading-axis speedj (an independent model of the sim's): per substep the whole
    change is scaled so the leading joint changes by at most ``a_max dt / substeps``."""
    out = []
    h = dt / substeps
    for _ in range(substeps):
        dv = qd_cmd - qd_ref
        lead = np.max(np.abs(dv))
        qd_ref = qd_ref + (dv if lead <= a_max * h else dv * (a_max * h / lead))
        out.append(qd_ref.copy())
    return qd_ref, out


@pytest.mark.parametrize("with_row", [True, False])
def test_commands_are_reached_within_the_tick_and_realised_speed_holds(with_row):
    rng = np.random.default_rng(4)
    J = rng.normal(size=(3, 6)) * 0.3  # point Jacobian [m/rad]
    v_max = 0.1
    providers = [JointVelocityLimit(QD_MAX), CartesianSpeed(v_max)]
    if with_row:
        providers.append(JointAccelerationLimit(A_MAX, QD_MAX))
    solver = make_solver("daqp")
    qd = np.zeros(6)
    lags, speeds = [], []
    for k in range(40):  # a nominal velocity that swings hard every 10 ticks
        sign = 1.0 if (k // 10) % 2 == 0 else -1.0
        nominal = sign * np.linalg.pinv(J) @ np.array([0.3, 0, 0.1])
        res = solve(build(velocity_tracking(nominal), providers, _ctx(J, qd)), solver)
        assert res.status == "optimal"
        qd, path = _speedj(qd, res.x, DT, A_MAX, substeps=20)
        lags.append(np.max(np.abs(qd - res.x)))
        speeds += [np.linalg.norm(J @ v) for v in path]
    if with_row:
        assert max(lags) < 1e-9  # every command reached before the next tick
        assert max(speeds) <= v_max * (1 + 1e-9)
    else:  # the test can fail: without the row the robot lags its commands
        assert max(lags) > 0.05


def test_a_tick_whose_hard_rows_conflict_within_reach_is_planned_past_it():
    """From rest, the peg 15 px inside the 20 px field-of-view margin: the barrier asks for
    more image speed than one tick's reach gives. The servo plans without the reach row
    (the record says so) instead of failing the tick; with enough reach it does not."""
    from qpservo.control import Goal, StereoServo
    from qpservo.model.camera import project
    from qpservo.model.point_mass import PointMassModel
    from qpservo.settings.controller import ControllerSettings
    from qpservo.testing.kinsim import make_scene

    sc = make_scene(0)
    M = {s: sc.cams[s].M for s in ("left", "right")}
    p = sc.p0.copy()
    y = {s: project(M[s], p) for s in M}
    y["left"] = np.array([5.0, y["left"][1]])  # measured 5 px from the image's left edge
    yh = {s: project(M[s], sc.hole) for s in M}
    goal = Goal({s: y[s] + np.array([30.0, 0.0]) for s in M})

    def tick(a_max):
        settings = ControllerSettings(joint_acceleration_rad_s2=a_max, law="calibrated")
        servo = StereoServo(PointMassModel(), M["left"], M["right"], settings, M_true=M)
        return servo.tick(p, y, yh, goal, 1 / 30, qd_now=np.zeros(3))[1]

    tight = tick(1e-4)  # [m/s^2]: a reach of 3 um/s
    assert tight.status != "failed" and tight.reach_relaxed
    assert tick(50.0).reach_relaxed is False
