"""UR3e closed loop (Pinocchio model, ideal velocity tracking, no MuJoCo): the real
relations parser, the phase machine and the adaptive stereo servo from a wrong camera
guess; joint position and velocity limits respected."""

from pathlib import Path

import numpy as np
import pytest

from qpservo.control.servo import StereoServo
from qpservo.model.camera import look_at, project
from qpservo.phases import PhaseMachine, PhaseSpec
from qpservo.settings.controller import ControllerSettings
from qpservo.testing import ur3e_loop

relations = pytest.importorskip("relations")
kinematics = pytest.importorskip("qpservo.model.kinematics")

URDF = Path(__file__).resolve().parents[2] / "sim" / "assets" / "ur3e.urdf"
SIDES = ("left", "right")


class Limited:
    """The controller's model with tightened limits (to make them bind)."""

    def __init__(self, model, q_min, q_max, qd_max):
        self._m = model
        self.dof = model.dof
        self.q_min, self.q_max, self.qd_max = q_min, q_max, qd_max

    def point(self, q):
        return self._m.point(q)

    def point_jacobian(self, q):
        return self._m.point_jacobian(q)

    def frame_jacobian(self, q):
        return self._m.frame_jacobian(q)


@pytest.mark.skipif(not URDF.is_file(), reason="sim/assets/ur3e.urdf not in the tree")
@pytest.mark.parametrize("with_insertion", [False, True])
def test_ur3e_closed_loop_with_joint_limits(with_insertion):
    # the UR3e stereo scene of the benchmarks; the controller's point is 5 mm off
    true_model, ctrl_model, hole, Mt, nominal = ur3e_loop.scene(URDF, seed=5)
    q = ur3e_loop.Q0.copy()
    q_min = np.full(6, -2 * np.pi)
    q_max = np.full(6, 2 * np.pi)
    qd_max = np.full(6, 0.35)
    model = Limited(ctrl_model, q_min, q_max, qd_max)
    bound_hit = 0
    settings = ControllerSettings(max_speed_m_s=0.08)
    servo = StereoServo(model, nominal["left"], nominal["right"], settings)
    params = {"delta": 40, "lateral": 60, "hover": 15}
    approach = relations.compile("|u_peg - u_hole| < lateral and v_peg < v_hole - delta", params)
    align = relations.compile("u_peg = u_hole and v_peg = v_hole - hover", params)
    specs = [
        PhaseSpec.from_compiled("approach", "approach", approach, tolerance_px=1.0, dwell_s=0.3),
        PhaseSpec.from_compiled("alignment", "alignment", align, tolerance_px=0.5, dwell_s=0.3),
    ]
    insertion = relations.compile("|u_peg - u_hole| < 3")
    if with_insertion:
        specs.append(PhaseSpec.from_compiled("insertion", "insertion", insertion))
    machine = PhaseMachine(specs, settings)
    worst_insertion = np.inf
    z_start = None
    rng = np.random.default_rng(0)
    dt = 1 / 30
    yh = {s: project(Mt[s], hole) for s in SIDES}
    worst_approach = np.inf
    for k in range(900):
        t = k * dt
        pt = true_model.point(q)
        y = {s: project(Mt[s], pt) + rng.normal(scale=0.1, size=2) for s in SIDES}
        yhm = {s: yh[s] + rng.normal(scale=0.1, size=2) for s in SIDES}
        goal = machine.step(t, ctrl_model.point(q), y, yhm, servo.estimates())
        if machine.finished or machine.failed:
            break
        qd, rec = servo.tick(q, y, yhm, goal, dt)
        assert rec.status == "optimal", rec
        assert np.all(np.abs(qd) <= qd_max + 1e-6)
        if machine.phase.name == "insertion":
            if z_start is None:
                z_start = pt[2]
            s8 = np.concatenate([np.r_[project(Mt[s], pt), yh[s]] for s in SIDES])
            worst_insertion = min(worst_insertion, float(np.min(insertion.b - insertion.A @ s8)))
        if machine.phase.name == "approach":
            s8 = np.concatenate([np.r_[project(Mt[s], pt), yh[s]] for s in SIDES])
            worst_approach = min(worst_approach, float(np.min(approach.b - approach.A @ s8)))
        q = q + dt * qd
        assert np.all(q >= q_min - 1e-9) and np.all(q <= q_max + 1e-9)
        bound_hit += int(np.any(np.abs(qd) > qd_max - 1e-6))
    assert machine.failed is None
    assert machine.finished, machine.status.events
    assert worst_approach > -0.5
    pt = true_model.point(q)
    if with_insertion:
        # guided descent: insertion_depth_m down with |u_peg - u_hole| < 3 kept in both views
        assert z_start - pt[2] >= settings.insertion_depth_m - 1e-3
        assert worst_insertion > -0.5
        return
    # the alignment target was reached: peg hover px above the hole in both views
    for s in SIDES:
        y = project(Mt[s], pt)
        assert abs(y[0] - yh[s][0]) < 2.0 and abs(y[1] - (yh[s][1] - 15)) < 2.0


@pytest.mark.skipif(not URDF.is_file(), reason="sim/assets/ur3e.urdf not in the tree")
def test_ur3e_tight_joint_position_limit_is_never_exceeded():
    model = kinematics.RobotModel.from_urdf(URDF, point_offset=(0, 0, 0.17))
    q = np.array([0.0, -1.9, 1.9, -1.57, -1.57, 0.0])
    hole = np.array([-0.30, -0.22, 0.0])
    cams = {
        s: look_at(np.array([-0.9, -0.6 + g * 0.2, 0.6]), hole, f_px=700)
        for s, g in (("left", 1), ("right", -1))
    }
    Mt = {s: c.M for s, c in cams.items()}
    q_min, q_max = np.full(6, -2 * np.pi), np.full(6, 2 * np.pi)
    q_min[0] = q[0] - 0.05  # base joint: may turn at most 0.05 rad either way
    q_max[0] = q[0] + 0.05
    lim = Limited(model, q_min, q_max, np.full(6, 1.0))
    servo = StereoServo(lim, Mt["left"], Mt["right"], ControllerSettings())
    from qpservo.control import Goal

    target = hole + np.array([0.0, 0.0, 0.06])  # needs far more than 0.05 rad of base turn
    goal = Goal({s: project(Mt[s], target) for s in SIDES})
    yh = {s: project(Mt[s], hole) for s in SIDES}
    hit = False
    for _ in range(150):
        y = {s: project(Mt[s], model.point(q)) for s in SIDES}
        qd, rec = servo.tick(q, y, yh, goal, 1 / 30)
        assert rec.status == "optimal"
        q = q + qd / 30
        margin = ControllerSettings().joint_position_margin_rad
        assert q_min[0] + margin - 1e-9 <= q[0] <= q_max[0] - margin + 1e-9
        hit |= q[0] > q_max[0] - margin - 1e-3 or q[0] < q_min[0] + margin + 1e-3
    assert hit
