"""The per-tick constraint QP: an objective, constraint providers (one module per kind),
``build`` (stack) and ``solve`` (with infeasibility reporting)."""

from qpservo.qp.cartesian_speed import CartesianSpeed
from qpservo.qp.field_of_view import FieldOfView
from qpservo.qp.joint_acceleration_limit import JointAccelerationLimit
from qpservo.qp.joint_position_limit import JointPositionLimit
from qpservo.qp.joint_velocity_limit import JointVelocityLimit
from qpservo.qp.objective import velocity_tracking
from qpservo.qp.orientation_hold import OrientationHold
from qpservo.qp.problem import QPProblem, build
from qpservo.qp.relation_barrier import RelationBarrier, as_inequalities
from qpservo.qp.solve import InfeasibleTick, QPResult, solve
from qpservo.qp.solvers import make_solver
from qpservo.qp.types import (
    Bounds,
    Constraint,
    Equality,
    Objective,
    Provider,
    TickContext,
    View,
    ViewStack,
)

__all__ = [
    "Bounds",
    "CartesianSpeed",
    "Constraint",
    "Equality",
    "FieldOfView",
    "InfeasibleTick",
    "JointAccelerationLimit",
    "JointPositionLimit",
    "JointVelocityLimit",
    "Objective",
    "OrientationHold",
    "Provider",
    "QPProblem",
    "QPResult",
    "RelationBarrier",
    "TickContext",
    "View",
    "ViewStack",
    "as_inequalities",
    "build",
    "make_solver",
    "solve",
    "velocity_tracking",
]
