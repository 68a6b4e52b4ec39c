"""Kinematic eye-in-hand simulation (no MuJoCo): a free-flying camera over a planar
refuelling port, driven by ``EyeInHandServo`` through the same QP as the arm.

The port (``PortSpec``, keyed or keyless) lies in the world plane z = 0, its axis +z.
The desired camera pose is ``z_star`` above the port centre looking down its axis. A
seed draws the start: the desired pose moved by (dx, dy) in +-``lateral_m``, dz in
+-``depth_m``, turned by +-``yaw_deg`` about the optical axis and tilted by up to
``tilt_deg`` about a random horizontal axis through the port centre (an orbit, as after
a coarse positioning that keeps the port in view). Every tick the exact image of the
region (``PlanarTarget``: projected contours, exact moments) and the exact target plane
(what a depth image gives) are measured; the camera moves by the commanded twist.

Used by tests/control/test_eye_in_hand_kinsim.py and benchmarks/moment_servo_bench.py.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from qpservo.control.eye_in_hand import (
    EyeInHandServo,
    FreeCamera,
    MomentGoal,
    RegionObservation,
)
from qpservo.run.convergence import OVERSHOOT_FLOOR, line_deviation, overshoot
from qpservo.settings.eye_in_hand import EyeInHandSettings
from qpservo.task.port import PortSpec, desired_pose, pose_error, start_pose
from qpservo.testing.planar_projector import PlanarTarget, move_camera, rotation

__all__ = [
    "KinsimResult",
    "desired_pose",
    "move_camera",
    "observe",
    "pose_error",
    "rotation",
    "run",
    "start_pose",
]

# a RealSense-like colour camera at 640 x 480 (D455-like, ~79 x 64 deg field of view)
K_DEFAULT = np.array([[385.0, 0.0, 319.5], [0.0, 385.0, 239.5], [0.0, 0.0, 1.0]])
SIZE_DEFAULT = (640, 480)
# convergence: the pose tolerances
TOL_LATERAL_MM, TOL_DEPTH_MM, TOL_YAW_DEG = 0.5, 1.0, 0.5


def observe(target: PlanarTarget, T_wc: np.ndarray) -> RegionObservation:
    return RegionObservation.from_contours(target.image_contours(T_wc), plane=target.plane(T_wc))


@dataclass(frozen=True)
class KinsimResult:
    seed: int
    keyed: bool
    converged: bool
    convergence_time_s: float | None  # from then on within tolerance
    final: dict[str, float]  # pose_error at the end
    overshoot: dict[str, float]  # per feature: crossing past zero / initial error
    path_deviation_px: float  # centroid path's largest distance from the straight line
    alpha_controlled: bool
    ticks: int
    errors: dict[str, np.ndarray] = field(repr=False)  # per feature (ticks,)
    centroid_px: np.ndarray = field(repr=False)  # (ticks, 2)


def _converged(err: dict[str, float], keyed: bool) -> bool:
    ok = err["lateral_mm"] <= TOL_LATERAL_MM and err["depth_mm"] <= TOL_DEPTH_MM
    return ok and (not keyed or err["yaw_deg"] <= TOL_YAW_DEG)


def run(
    seed: int,
    *,
    keyed: bool = True,
    settings: EyeInHandSettings | None = None,
    z_star: float = 0.15,
    dt: float = 1 / 30,
    max_time_s: float = 10.0,
    K: np.ndarray = K_DEFAULT,
    port: PortSpec | None = None,
) -> KinsimResult:
    """One episode from ``start_pose(seed)``; returns its figures."""
    port = port or PortSpec(keyed=keyed)
    target = PlanarTarget(tuple(port.region_contours()), np.eye(4))
    T_des = desired_pose(z_star)
    goal = MomentGoal(target.moments(T_des), z_star)
    servo = EyeInHandServo(FreeCamera(), K, SIZE_DEFAULT, settings)
    T = start_pose(seed, z_star=z_star)
    q = np.zeros(6)
    errs: dict[str, list[float]] = {}
    cen, conv_t, alpha_on = [], None, False
    n = int(round(max_time_s / dt))
    for k in range(n):
        obs = observe(target, T)
        cen.append(K[:2, :2] @ [obs.moments.xg, obs.moments.yg] + K[:2, 2])
        v, rec = servo.tick(q, obs, goal, dt)
        alpha_on = alpha_on or rec.alpha_controlled
        for name, e in rec.errors.items():
            errs.setdefault(name, []).append(e)
        ok = _converged(pose_error(T, T_des), port.keyed)
        conv_t = (conv_t if conv_t is not None else k * dt) if ok else None
        T = move_camera(T, v, dt)
    final = pose_error(T, T_des)
    series = {k: np.asarray(v) for k, v in errs.items()}
    return KinsimResult(
        seed=seed,
        keyed=port.keyed,
        converged=_converged(final, port.keyed),
        convergence_time_s=conv_t,
        final=final,
        overshoot={k: overshoot(v, OVERSHOOT_FLOOR[k]) for k, v in series.items()},
        path_deviation_px=line_deviation(np.asarray(cen)),
        alpha_controlled=alpha_on,
        ticks=n,
        errors=series,
        centroid_px=np.asarray(cen),
    )
