"""The eye-in-hand episode's safe stops and the checks behind them.

At convergence the image features have settled; two things the features cannot tell are
checked before the run may end as converged: the depth image's distance to the port
against the taught one (:func:`depth_disagreement_mm`: blur or defocus moved the edges
the moments see), and whether the port's angle was resolved in the settled frames
(:func:`yaw_verdict`: the key hidden, the grey image's read not resolved, or the reads
wandering more than the success bound). Each failing check is a safe stop with the
reason, never a success nor a silent failure.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from qpservo.errors import QPServoError


class PortLost(QPServoError, RuntimeError):
    """Too many frames in a row without the port (the episode's safe stop)."""


class SpeedExceeded(QPServoError, RuntimeError):
    """The arm moves the camera faster than the guard allows (a safe stop)."""


class DepthDisagrees(QPServoError, RuntimeError):
    """The image features settled at a distance the depth image contradicts (a safe
    stop: the chain cannot see through this image)."""


class YawUnresolved(QPServoError, RuntimeError):
    """The image features settled but the port's angle was not resolved in the settled
    frames (a safe stop: the yaw cannot be claimed either way)."""


#: the exceptions that end an episode in a safe stop (status failed, the reason reported)
SAFE_STOPS = (PortLost, SpeedExceeded, DepthDisagrees, YawUnresolved)


def plane_distance_m(obs: Any) -> float | None:
    """Distance [m] along the ray through the region's centroid to its fitted plane
    ``1/Z = A x + B y + C`` (Z at the centroid), None without a plane."""
    if obs.plane is None:
        return None
    A, B, C = obs.plane
    inv = A * obs.moments.xg + B * obs.moments.yg + C
    return 1.0 / inv if inv > 0 else None


def depth_disagreement_mm(obs: Any, taught: Any) -> float | None:
    """(Z now - Z taught) [mm] of :func:`plane_distance_m`: how far the depth image puts
    the port from where it was taught once the image features say it is there."""
    z, z0 = plane_distance_m(obs), plane_distance_m(taught)
    return None if z is None or z0 is None else 1e3 * (z - z0)


def check_depth(dz_mm: float | None, tol_mm: float) -> None:
    """Raise ``DepthDisagrees`` when the depth disagreement ``dz_mm`` [mm] (see
    :func:`depth_disagreement_mm`) exceeds ``tol_mm`` (the moments settled where the
    image's edge is not the port's: blur, defocus)."""
    if dz_mm is not None and abs(dz_mm) > tol_mm:
        raise DepthDisagrees(
            f"safe stop: the image features settled but the depth image puts the port "
            f"{dz_mm:+.2f} mm from the taught distance (bound {tol_mm} mm): the image does "
            "not resolve the port's edge (blur, defocus?)"
        )


def observability(alpha_observable: bool) -> str:
    """The report's words on whether the yaw is servoed (the goal decides)."""
    if alpha_observable:
        return (
            "alpha observable: the desired region has an orientation (keyed port); "
            "w_z servoed on alpha"
        )
    return (
        "alpha unobservable: the desired region has no orientation (ring-symmetric port); "
        "w_z held, yaw not servoed"
    )


def yaw_verdict(reads: Sequence[Any], *, bound_deg: float) -> str | None:
    """Why the angle is not resolved over the settled frames, or None when it is.

    ``reads``: the frames' :class:`~qpservo.perception.port_angle.AngleRead` (None: the
    frame had no read). Not resolved: a frame without a read or with an unresolved one,
    or reads spreading over more than ``bound_deg`` [deg] (the success bound on yaw: a
    settled alpha whose read wanders that much says nothing about the yaw)."""
    if not reads:
        return "no settled frame"
    bad = [r for r in reads if r is None or not r.ok]
    if bad:
        why = next((r.reason for r in bad if r is not None), "no angle read")
        return f"the angle is not resolved in {len(bad)} of {len(reads)} settled frames ({why})"
    th = [r.theta_deg for r in reads]
    spread = max(th) - min(th)
    if spread > bound_deg:
        return (
            f"the angle's reads spread over {spread:.2f} deg in the settled frames "
            f"(bound {bound_deg:g} deg)"
        )
    return None
