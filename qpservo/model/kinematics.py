"""The controller's robot model: Pinocchio kinematics built from a URDF.

``RobotModel.from_urdf`` reads the same URDF the simulated world imports (for the
UR3e: ``sim/assets/ur3e.urdf``, located by the caller, since qpservo never imports
sim). All quantities are in the robot's base frame (the URDF root), SI units.

The *tracked point* is a fixed point on the tool, given by ``point_offset`` in the
tip frame (for the peg-in-hole task: the centre of the peg's bottom face as the
controller believes it to be).

Example::

    model = RobotModel.from_urdf("sim/assets/ur3e.urdf", point_offset=(0, 0, 0.17))
    p = model.point(q)            # (3,)
    J = model.point_jacobian(q)   # (3, 6), p_dot = J @ q_dot
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


class PointKinematics(NamedTuple):
    """The tracked point's kinematics at one configuration (base frame)."""

    p: np.ndarray  # (3,) tracked point [m]
    J_p: np.ndarray  # (3, dof) point Jacobian, p_dot = J_p q_dot [m/rad]
    J_w: np.ndarray  # (3, dof) angular Jacobian, base-frame axes [1/s per rad/s]
    #: (6, dof) ``[J_p; J_w]`` stacked (C order), or None (then stack the two)
    J: np.ndarray | None = None


class RobotModel:
    """Forward kinematics and Jacobians of a serial arm (Pinocchio).

    Attributes:
        dof: number of joints.
        joint_names: names of the actuated joints, in configuration order.
        q_min, q_max: joint position limits, shape (dof,) [rad].
        qd_max: joint speed limits, shape (dof,) [rad/s].
        tip_frame: name of the frame the tracked point is attached to.
        point_offset: tracked point in the tip frame, shape (3,) [m].
    """

    def __init__(
        self,
        model: pin.Model,
        *,
        tip_frame: str = "tool0",
        point_offset: Sequence[float] = (0.0, 0.0, 0.0),
    ) -> None:
        if not model.existFrame(tip_frame):
            names = [f.name for f in model.frames]
            raise ValueError(f"tip frame {tip_frame!r} is not in the model; frames are {names}")
        if model.nq != model.nv:
            raise ValueError(
                f"only revolute/prismatic joints are supported (nq={model.nq} != nv={model.nv})"
            )
        offset = np.asarray(point_offset, dtype=np.float64)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise ValueError(f"point_offset must be 3 finite numbers [m], got {point_offset!r}")
        self._model = model
        self._q_shape = (model.nq,)
        self._tip_id = model.getFrameId(tip_frame)
        # a private copy with an operational frame at the tracked point: one
        # computeFrameJacobian call then gives p, J_p and J_w together
        tip = model.frames[self._tip_id]
        self._point_model = pin.Model(model)
        self._point_id = self._point_model.addFrame(
            pin.Frame(
                "qpservo_tracked_point",
                tip.parentJoint,
                self._tip_id,
                tip.placement * pin.SE3(np.eye(3), offset),
                pin.FrameType.OP_FRAME,
            )
        )
        self._data = model.createData()
        self._point_data = self._point_model.createData()
        self._point_oMf = self._point_data.oMf  # the frames' placements (updated in place)
        self.tip_frame = tip_frame
        self.point_offset = offset
        self.point_offset.setflags(write=False)
        self.joint_names: tuple[str, ...] = tuple(model.names[1:])
        self.q_min = np.array(model.lowerPositionLimit, dtype=np.float64)
        self.q_max = np.array(model.upperPositionLimit, dtype=np.float64)
        self.qd_max = np.array(model.velocityLimit, dtype=np.float64)
        for a in (self.q_min, self.q_max, self.qd_max):
            a.setflags(write=False)

    @classmethod
    def from_urdf(
        cls,
        path: str | Path,
        *,
        tip_frame: str = "tool0",
        point_offset: Sequence[float] = (0.0, 0.0, 0.0),
    ) -> RobotModel:
        """Build the model from a URDF file (kinematics and limits only)."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"URDF not found: {path} (for the UR3e: sim/assets/ur3e.urdf)")
        model = pin.buildModelFromUrdf(str(path))
        return cls(model, tip_frame=tip_frame, point_offset=point_offset)

    def with_point_offset(self, point_offset: Sequence[float]) -> RobotModel:
        """A copy of this model tracking another point of the tip frame."""
        return RobotModel(self._model, tip_frame=self.tip_frame, point_offset=point_offset)

    @property
    def dof(self) -> int:
        return int(self._model.nq)

    @property
    def pinocchio_model(self) -> pin.Model:
        return self._model

    def _q(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=np.float64)
        if q.shape != self._q_shape:
            raise ValueError(f"q must have shape ({self.dof},), got {q.shape}")
        return q

    def _fk(self, q: np.ndarray) -> pin.SE3:
        pin.framesForwardKinematics(self._model, self._data, self._q(q))
        return self._data.oMf[self._tip_id]

    def flange_pose(self, q: np.ndarray) -> np.ndarray:
        """Pose of the tip frame in the base frame, shape (4, 4)."""
        return np.array(self._fk(q).homogeneous)

    def point(self, q: np.ndarray) -> np.ndarray:
        """Tracked point in the base frame, shape (3,) [m]."""
        T = self._fk(q)
        return np.array(T.translation + T.rotation @ self.point_offset)

    def frame_jacobian(self, q: np.ndarray) -> np.ndarray:
        """Jacobian of the tip frame, shape (6, dof): ``[v; w] = J q_dot`` with v the velocity of
        the tip frame's origin and w its angular velocity, both in base-frame axes
        (LOCAL_WORLD_ALIGNED)."""
        q = self._q(q)
        J = pin.computeFrameJacobian(
            self._model, self._data, q, self._tip_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        return np.array(J)

    def kinematics(self, q: np.ndarray) -> PointKinematics:
        """``p``, ``J_p`` and ``J_w`` of the tracked point in one pass (what a control tick
        needs); equal to :meth:`point`, :meth:`point_jacobian` and ``frame_jacobian[3:]``."""
        J = pin.computeFrameJacobian(
            self._point_model, self._point_data, self._q(q), self._point_id, _LWA
        )
        p = np.array(self._point_oMf[self._point_id].translation)  # (a view into data: copy)
        return PointKinematics(p, J[:3], J[3:], J)

    def point_jacobian(self, q: np.ndarray) -> np.ndarray:
        """Jacobian of the tracked point, shape (3, dof): ``p_dot = J q_dot`` (base frame)."""
        J = self.frame_jacobian(q)  # also updates the frame placement
        r = self._data.oMf[self._tip_id].rotation @ self.point_offset
        return J[:3] - _skew(r) @ J[3:]
