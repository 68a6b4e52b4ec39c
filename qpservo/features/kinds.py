"""Feature kinds for the servo: each has a value, a desired value, an error and an
interaction matrix over the camera twist (ViSP's ``interaction()`` / ``error()`` split).

Two kinds sit side by side: :class:`PointFeature` (an image point, the stereo servo's
feature seen from one camera) and :class:`MomentFeature` (a region's normalised moments).
A controller stacks ``error()`` (k,) and ``interaction()`` (k, 6) of its features; it
never needs to know which kind it holds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from qpservo.features.moment_features import (
    FEATURE_NAMES,
    MomentFeatures,
    moment_interaction,
)
from qpservo.features.moments import Moments


class Feature(Protocol):
    """A visual feature: ``names`` (k,), ``error()`` (k,), ``interaction()`` (k, 6) over
    the camera twist (v [m/s], w [rad/s]) in the camera frame."""

    @property
    def names(self) -> tuple[str, ...]: ...

    def error(self) -> np.ndarray: ...

    def interaction(self) -> np.ndarray: ...


def point_interaction(x: float, y: float, depth_m: float) -> np.ndarray:
    """The classical (2, 6) interaction of a normalised image point at depth ``depth_m``."""
    if not depth_m > 0:
        raise ValueError(f"point depth must be positive, got {depth_m} m")
    iz = 1.0 / depth_m
    return np.array(
        [
            [-iz, 0.0, x * iz, x * y, -(1 + x * x), y],
            [0.0, -iz, y * iz, 1 + y * y, -x * y, -x],
        ]
    )


@dataclass(frozen=True)
class PointFeature:
    """A normalised image point ``s`` (2,) servoed to ``s_star`` (2,); ``depth_m`` is the
    point's (estimated) depth."""

    s: np.ndarray
    s_star: np.ndarray
    depth_m: float
    names: tuple[str, ...] = ("x", "y")

    def error(self) -> np.ndarray:
        return np.asarray(self.s, float) - np.asarray(self.s_star, float)

    def interaction(self) -> np.ndarray:
        return point_interaction(float(self.s[0]), float(self.s[1]), self.depth_m)


def wrap_half_turn(a: float) -> float:
    """An angle difference [rad] wrapped to [-pi/2, pi/2) (alpha is defined modulo pi)."""
    return (a + math.pi / 2) % math.pi - math.pi / 2


@dataclass(frozen=True)
class MomentFeature:
    """The region's (x_n, y_n, a_n[, alpha]) against the desired region's.

    alpha is a controlled component only when both regions have an orientation
    (``alpha_controlled``); otherwise it is dropped from ``names``/``error``/
    ``interaction`` and the rotation about the optical axis is left to the caller."""

    current: MomentFeatures
    desired: MomentFeatures
    L: np.ndarray  # (4, 6), the alpha row NaN when undefined
    alpha_controlled: bool

    @classmethod
    def from_moments(
        cls,
        m: Moments,
        m_star: Moments,
        z_star: float,
        *,
        plane: tuple[float, float, float] | None = None,
        interaction_at: str = "current",
    ) -> MomentFeature:
        """``m``, ``m_star``: current and desired moments (normalised coordinates);
        ``z_star`` [m]: the desired depth. ``interaction_at`` = ``"current"`` (L at the
        current region, with ``plane`` or the parallel-plane default), ``"desired"`` (L at
        the desired region, plane parallel at ``z_star``) or ``"mean"`` of both."""
        a_star = m_star.m00
        cur = MomentFeatures.from_moments(m, a_star, z_star)
        des = MomentFeatures.from_moments(m_star, a_star, z_star)
        if interaction_at == "current":
            L = moment_interaction(m, a_star, z_star, plane)
        elif interaction_at == "desired":
            L = moment_interaction(m_star, a_star, z_star, (0.0, 0.0, 1.0 / z_star))
        elif interaction_at == "mean":
            L = 0.5 * (
                moment_interaction(m, a_star, z_star, plane)
                + moment_interaction(m_star, a_star, z_star, (0.0, 0.0, 1.0 / z_star))
            )
        else:
            raise ValueError(
                f"interaction_at must be 'current', 'desired' or 'mean', not {interaction_at!r}"
            )
        return cls(cur, des, L, cur.alpha_observable and des.alpha_observable)

    @property
    def names(self) -> tuple[str, ...]:
        return FEATURE_NAMES if self.alpha_controlled else FEATURE_NAMES[:3]

    def error(self) -> np.ndarray:
        e = self.current.s[:3] - self.desired.s[:3]
        if not self.alpha_controlled:
            return e
        return np.r_[e, wrap_half_turn(float(self.current.s[3] - self.desired.s[3]))]

    def interaction(self) -> np.ndarray:
        return self.L if self.alpha_controlled else self.L[:3]


def plane_tilt(plane: tuple[float, float, float]) -> np.ndarray:
    """(t_x, t_y) = (A / C, B / C) of the plane ``1/Z = A x + B y + C``: the image of the
    plane normal's direction (0 when the optical axis is along the normal)."""
    A, B, C = (float(p) for p in plane)
    if abs(C) < 1e-12:
        raise ValueError("the plane contains the optical axis (C = 0): tilt undefined")
    return np.array([A / C, B / C])


@dataclass(frozen=True)
class PlaneFeature:
    """The target plane's tilt ``(t_x, t_y)`` (see :func:`plane_tilt`), from a depth image,
    servoed to ``s_star`` (0 for an optical axis along the plane normal). A static
    direction's image moves with the camera rotation only::

        t_x_dot = t_x t_y w_x - (1 + t_x^2) w_y + t_y w_z
        t_y_dot = (1 + t_y^2) w_x - t_x t_y w_y - t_x w_z
    """

    s: np.ndarray
    s_star: np.ndarray
    names: tuple[str, ...] = ("t_x", "t_y")

    @classmethod
    def from_plane(cls, plane, s_star=(0.0, 0.0)) -> PlaneFeature:
        return cls(plane_tilt(plane), np.asarray(s_star, float))

    def error(self) -> np.ndarray:
        return np.asarray(self.s, float) - self.s_star

    def interaction(self) -> np.ndarray:
        tx, ty = (float(v) for v in self.s)
        return np.array(
            [
                [0.0, 0.0, 0.0, tx * ty, -(1 + tx * tx), ty],
                [0.0, 0.0, 0.0, 1 + ty * ty, -tx * ty, -tx],
            ]
        )
