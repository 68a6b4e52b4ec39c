"""The kinematic model the controller needs, and the simplest one: a free point."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from qpservo.model.kinematics import PointKinematics


class KinematicModel(Protocol):
    """What the controller needs of a robot model (``qpservo.model.kinematics.RobotModel``).

    ``kinematics(q)`` (p, J_p, J_w in one pass) is optional: a model with only ``point``,
    ``point_jacobian`` and ``frame_jacobian`` works through :func:`kinematics_of`."""

    @property
    def dof(self) -> int: ...
    @property
    def q_min(self) -> np.ndarray: ...
    @property
    def q_max(self) -> np.ndarray: ...
    @property
    def qd_max(self) -> np.ndarray: ...

    def point(self, q: np.ndarray) -> np.ndarray: ...
    def point_jacobian(self, q: np.ndarray) -> np.ndarray: ...
    def frame_jacobian(self, q: np.ndarray) -> np.ndarray: ...


def kinematics_of(model: KinematicModel) -> Callable[[np.ndarray], PointKinematics]:
    """The model's one-pass ``kinematics`` if it has one, else one composed of its parts."""
    fast = getattr(model, "kinematics", None)
    if fast is not None:
        return fast

    def composed(q: np.ndarray) -> PointKinematics:
        return PointKinematics(model.point(q), model.point_jacobian(q), model.frame_jacobian(q)[3:])

    return composed


class PointMassModel:
    """A free point moved by its velocity (``q = p``, ``J_p = I``, no orientation): the
    kinematic stereo simulation's "robot"."""

    _J = np.vstack([np.eye(3), np.zeros((3, 3))])
    _J.setflags(write=False)
    _J_P, _J_W = _J[:3], _J[3:]

    def __init__(self, *, qd_max: float = 1.0, extent_m: float = 10.0) -> None:
        self.dof = 3
        self.q_min = np.full(3, -extent_m)
        self.q_max = np.full(3, extent_m)
        self.qd_max = np.full(3, qd_max)

    def point(self, q: np.ndarray) -> np.ndarray:
        return np.asarray(q, float).copy()

    def kinematics(self, q: np.ndarray) -> PointKinematics:
        return PointKinematics(self.point(q), self._J_P, self._J_W, self._J)

    def point_jacobian(self, q: np.ndarray) -> np.ndarray:
        return np.eye(3)

    def frame_jacobian(self, q: np.ndarray) -> np.ndarray:
        return np.vstack([np.eye(3), np.zeros((3, 3))])
