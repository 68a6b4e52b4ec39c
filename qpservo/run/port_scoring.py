"""The eye-in-hand episode's per-run figures that are not pose errors: the safety record
(peak camera speed, peak joint speed) and the perception counters."""

from __future__ import annotations

from typing import Any

import numpy as np


def safety_record(
    cam_pos: list[np.ndarray],
    qd_ratio: list[float],
    *,
    dt_s: float,
    bound_m_s: float,
    robot: Any,
) -> dict[str, Any]:
    """Peak camera speed (from the true camera positions ``cam_pos`` (3,) [m], one per
    control period ``dt_s`` [s]) against ``bound_m_s``, the peak measured joint speed over
    its bound (``qd_ratio``), ``contact_force_N`` when ``robot`` senses force (the wrist
    camera never touches)."""
    p = np.asarray(cam_pos, float).reshape(-1, 3)
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / dt_s if len(p) > 1 else np.zeros(0)
    peak = float(v.max()) if v.size else 0.0
    jr = float(max(qd_ratio)) if qd_ratio else 0.0
    force = getattr(robot, "contact_force_N", None)
    return {
        "peak_camera_speed_m_s": peak,
        "camera_speed_bound_m_s": bound_m_s,
        "peak_joint_speed_ratio": jr,
        "contact_force_N": float(force()) if callable(force) else None,
        # 5 % over the bound: one period's finite difference of a servoed arm's motion
        "within_bounds": bool(peak <= 1.05 * bound_m_s and jr <= 1.0 + 1e-6),
    }


def longest_lost_run(statuses: list[str]) -> int:
    """The longest run of ``lost`` / ``rejected`` frames in the chain's statuses."""
    best = run = 0
    for x in statuses:
        run = run + 1 if x in ("lost", "rejected") else 0
        best = max(best, run)
    return best


def nanmin(x: list[float]) -> float | None:
    """The smallest finite value of ``x``, None when there is none."""
    a = np.asarray(x, float)
    return float(np.nanmin(a)) if np.isfinite(a).any() else None
