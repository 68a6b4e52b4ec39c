"""Scripted motion of the true peg point (tests and benchmarks of the simulated rim).

:func:`goto_true_point` drives a world's arm by resolved rate on the ground-truth peg point
with the tool's orientation held: no vision, no estimate. The world is duck-typed (a
``sim.world.World``: ``truth()``, ``joint_positions()``, ``command_joint_velocity()``,
``tick()``), so qpservo does not import sim.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from qpservo.model.kinematics import RobotModel


def goto_true_point(
    world: Any,
    model: RobotModel,
    target: np.ndarray,
    *,
    tol_m: float,
    speed_m_s: float,
    timeout_s: float,
    gain: float = 2.0,
) -> bool:
    """Move the true peg point to ``target`` (3,) [m] (base frame) at up to ``speed_m_s``;
    True once within ``tol_m``, False after ``timeout_s`` of simulated time. ``model``: the
    arm with the true peg-point offset (``RobotModel.from_urdf(..., point_offset=...)``)."""
    target = np.asarray(target, float)
    for _ in range(int(round(timeout_s / world.control_period_s))):
        e = target - world.truth().peg_point
        if np.linalg.norm(e) < tol_m:
            return True
        v = gain * e
        if np.linalg.norm(v) > speed_m_s:
            v *= speed_m_s / np.linalg.norm(v)
        q = world.joint_positions()
        A = np.vstack([model.point_jacobian(q), model.frame_jacobian(q)[3:]])
        world.command_joint_velocity(np.linalg.solve(A, np.r_[v, 0.0, 0.0, 0.0]))
        world.tick()
    return False
