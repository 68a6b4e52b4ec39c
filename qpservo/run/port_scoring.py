"""The eye-in-hand episode's per-run figures: the success and convergence time against the
task's bounds, the safety record (peak camera speed, peak joint speed) and the perception
counters."""

from __future__ import annotations

from typing import Any

import numpy as np

from qpservo.perception.port_chain import STATUSES
from qpservo.run.convergence import settle_time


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


def convergence(e: dict, L, s, *, obs_alpha: bool, stopped: bool):
    """The final pose error (the truth's ``e`` after the last tick), the time the logged
    poses settled within the task's success bounds ``s``, and the success: settled within
    ``s.max_time_s``, the last sample and the final pose within the bounds, not stopped.
    -> (final dict, convergence time [s] or None, success)."""
    final = {
        "lateral_mm": e["lateral_mm"],
        "depth_mm": e["depth_mm"],
        "yaw_deg": e["yaw_deg"] if obs_alpha else None,
        "tilt_deg": e["tilt_deg"],
    }

    def within(p: dict) -> bool:
        return (
            p["lateral_mm"] <= s.lateral_mm
            and p["depth_mm"] <= s.depth_mm
            and (not obs_alpha or p["yaw_deg"] <= s.yaw_deg)
        )

    ok = np.array([within(p) for p in L.pose])
    conv_t = settle_time(ok, np.asarray(L.t))
    # the final pose too (after the last tick's motion), not only the last sample
    success = (
        not stopped and bool(ok[-1]) and within(e) and conv_t is not None
        and conv_t <= s.max_time_s
    )  # fmt: skip
    return final, conv_t, success


def perception_record(chain, L) -> dict:
    """The report's perception counters: the chain, frames per status, lost runs, the
    lowest match score."""
    return {
        "features": chain.features,
        "segmenter": type(chain.segmenter).__name__,
        "frames": {k: L.perception.count(k) for k in STATUSES if k in L.perception},
        "lost_or_rejected": sum(x in ("lost", "rejected") for x in L.perception),
        "max_lost_run": longest_lost_run(L.perception),
        "score_min": nanmin(L.score),
    }
