"""A UR3e stereo servo loop without a simulator, shared by the QP and peers benchmarks.

Pinocchio model, ideal velocity tracking, two pinhole cameras, the adaptive controller
starting from a 30 % / 15 deg / 10 cm wrong guess, the approach relation of the cylinder
task, then the alignment target. :func:`record` runs it and keeps every tick's inputs, so
a benchmark can replay exactly the same ticks through a fresh controller.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

import relations
from qpservo.control import Goal, StereoServo, TickRecord
from qpservo.model.camera import SIDES, look_at, perturbed, project
from qpservo.model.kinematics import RobotModel
from qpservo.phases import PhaseMachine, PhaseSpec
from qpservo.qp import QPProblem
from qpservo.settings.controller import ControllerSettings

Q0 = np.array([0.0, -1.9, 1.9, -1.57, -1.57, 0.0])  # start configuration [rad]
DT = 1 / 30  # control period [s]


@dataclass(frozen=True)
class TickInput:
    """What one tick was given."""

    q: np.ndarray  # (6,) [rad]
    y_peg: dict[str, np.ndarray]  # {side: (2,)} [px]
    y_hole: dict[str, np.ndarray]  # {side: (2,)} [px]
    goal: Goal


@dataclass(frozen=True)
class Recording:
    inputs: list[TickInput]
    records: list[TickRecord]
    problems: list[QPProblem]
    servo_args: tuple  # (model, M0_left, M0_right, settings) to build an identical servo


def scene(urdf: Path, seed: int):
    true_model = RobotModel.from_urdf(urdf, point_offset=(0, 0, 0.17))
    model = RobotModel.from_urdf(urdf, point_offset=(0, 0, 0.175))
    hole = np.array([-0.30, -0.22, 0.0])
    away = np.array([-0.7, -0.5, 0.6])
    away /= np.linalg.norm(away)
    side = np.cross([0, 0, 1.0], away)
    side /= np.linalg.norm(side)
    cams = {
        s: look_at(hole + 0.9 * away + g * 0.2 * side, hole + [0, 0, 0.08], f_px=700)
        for s, g in (("left", 1), ("right", -1))
    }
    nominal = {s: perturbed(cams[s], seed=seed + k).M for k, s in enumerate(SIDES)}
    return true_model, model, hole, {s: c.M for s, c in cams.items()}, nominal


def _machine(settings: ControllerSettings) -> PhaseMachine:
    params = {"delta": 40, "lateral": 60, "hover": 15}
    approach = relations.compile("|u_peg - u_hole| < lateral and v_peg < v_hole - delta", params)
    align = relations.compile(
        "|u_peg - u_hole| < lateral and u_peg = u_hole and v_peg = v_hole - hover", params
    )
    return PhaseMachine(
        [
            PhaseSpec.from_compiled("approach", "approach", approach, tolerance_px=1.0),
            PhaseSpec.from_compiled(
                "alignment", "alignment", align, tolerance_px=0.3, timeout_s=1e9
            ),
        ],
        settings,
    )


def record(urdf: str | Path, ticks: int, *, solver: str = "daqp", seed: int = 0) -> Recording:
    """Run ``ticks`` control ticks; keep each tick's inputs, record and built QP."""
    true_model, model, hole, Mt, nominal = scene(Path(urdf), seed)
    settings = ControllerSettings(solver=solver, max_speed_m_s=0.08)
    servo = StereoServo(model, nominal["left"], nominal["right"], settings)
    machine = _machine(settings)
    rng = np.random.default_rng(seed)
    yh = {s: project(Mt[s], hole) for s in SIDES}
    q = Q0.copy()
    inputs, records, problems = [], [], []
    for k in range(ticks):
        pt = true_model.point(q)
        y = {s: project(Mt[s], pt) + rng.normal(scale=0.1, size=2) for s in SIDES}
        yhm = {s: yh[s] + rng.normal(scale=0.1, size=2) for s in SIDES}
        goal = machine.step(k * DT, model.point(q), y, yhm, servo.estimates())
        qd, rec = servo.tick(q, y, yhm, goal, DT)
        inputs.append(TickInput(q, y, yhm, goal))
        records.append(rec)
        assert servo.last_problem is not None
        problems.append(servo.last_problem)
        q = q + DT * qd
    args = (model, nominal["left"], nominal["right"], settings)
    return Recording(inputs, records, problems, args)


def replay(rec: Recording) -> StereoServo:
    """A fresh controller in the recording's starting state (feed it ``rec.inputs`` in order)."""
    model, M0l, M0r, settings = rec.servo_args
    return StereoServo(model, M0l, M0r, settings)
