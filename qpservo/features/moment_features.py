"""Normalised image-moment features (x_n, y_n, a_n, alpha) and their interaction matrix.

Features of a region's moments ``m`` in normalised image coordinates (x = X/Z, y = Y/Z,
OpenCV camera frame: x right, y down, z forward), with the desired area ``a_star`` and
depth ``z_star`` [m] (Tahri & Chaumette 2005)::

    a_n = z_star sqrt(a_star / m00),  x_n = a_n x_g,  y_n = a_n y_g,
    alpha = 1/2 atan2(2 mu11, mu20 - mu02)

The interaction matrix ``L`` (4, 6) gives ``s_dot = L [v; w]`` for the camera twist in
the camera frame (the object still), a planar object ``1/Z = A x + B y + C``. It is
derived here by the chain rule ``L_s = (ds/dm) L_m`` from the raw moments' interaction
``L_m`` (Chaumette 2004, eq. 21 of the region-moment paper), with the partial derivatives
``ds/dm`` written out below; tests check it against finite differences of an exact
projector (``qpservo.testing.planar_projector``).

``alpha`` exists only for a region with an orientation: a disc, a ring or a regular
n-gon (n >= 3) has ``mu20 = mu02`` and ``mu11 = 0``. :func:`alpha_observable` says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qpservo.features.moments import Moments

FEATURE_NAMES = ("x_n", "y_n", "a_n", "alpha")
#: default of the alpha-observability test: anisotropy below this is "no orientation"
ANISOTROPY_TOL = 1e-2


def anisotropy(m: Moments) -> float:
    """``sqrt((mu20 - mu02)^2 + 4 mu11^2) / (mu20 + mu02)`` in [0, 1): 0 for a region
    with no orientation (disc, ring, regular polygon), 1 for a segment."""
    d, n, s = m.mu20 - m.mu02, 2.0 * m.mu11, m.mu20 + m.mu02
    return math.hypot(d, n) / s if s > 0 else 0.0


def alpha_observable(m: Moments, *, tol: float = ANISOTROPY_TOL) -> bool:
    """True when the region's orientation alpha is defined: ``anisotropy(m) > tol``."""
    return anisotropy(m) > tol


@dataclass(frozen=True)
class MomentFeatures:
    """``s`` (4,) = (x_n, y_n, a_n, alpha [rad]); ``alpha`` is NaN when unobservable."""

    s: np.ndarray
    alpha_observable: bool
    anisotropy: float

    @classmethod
    def from_moments(
        cls, m: Moments, a_star: float, z_star: float, *, tol: float = ANISOTROPY_TOL
    ) -> MomentFeatures:
        """Features of moments ``m`` (normalised coordinates), desired area ``a_star``
        (normalised units) at desired depth ``z_star`` [m]."""
        _check_desired(a_star, z_star)
        an = z_star * math.sqrt(a_star / m.m00)
        e = anisotropy(m)
        obs = e > tol
        alpha = 0.5 * math.atan2(2.0 * m.mu11, m.mu20 - m.mu02) if obs else math.nan
        s = np.array([an * m.xg, an * m.yg, an, alpha])
        s.setflags(write=False)
        return cls(s, obs, e)


def _check_desired(a_star: float, z_star: float) -> None:
    if not (a_star > 0 and z_star > 0 and math.isfinite(a_star) and math.isfinite(z_star)):
        raise ValueError(
            f"desired area a_star ({a_star}) and depth z_star ({z_star} m) must be positive"
        )


def raw_interaction(m: Moments, i: int, j: int, plane: tuple[float, float, float]) -> np.ndarray:
    """Interaction row (6,) of the raw moment ``m_ij`` (i + j <= 2) for the plane
    ``1/Z = A x + B y + C`` (Chaumette 2004)."""
    if i + j > 2:
        raise ValueError("the interaction of m_ij needs moments of order i + j + 1 <= 3")
    A, B, C = plane

    def g(a: int, b: int) -> float:
        return 0.0 if a < 0 or b < 0 else m.m(a, b)

    k = i + j + 3
    mij = g(i, j)
    return np.array(
        [
            -i * (A * mij + B * g(i - 1, j + 1) + C * g(i - 1, j)) - A * mij,
            -j * (A * g(i + 1, j - 1) + B * mij + C * g(i, j - 1)) - B * mij,
            k * (A * g(i + 1, j) + B * g(i, j + 1) + C * mij) - C * mij,
            k * g(i, j + 1) + j * g(i, j - 1),
            -k * g(i + 1, j) - i * g(i - 1, j),
            i * g(i - 1, j + 1) - j * g(i + 1, j - 1),
        ]
    )


_RAW = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2))


def feature_jacobian(m: Moments, a_star: float, z_star: float) -> np.ndarray:
    """``ds/dm`` (4, 6) of (x_n, y_n, a_n, alpha) over (m00, m10, m01, m20, m11, m02);
    the alpha row is NaN when the orientation is undefined (mu20 = mu02, mu11 = 0)."""
    _check_desired(a_star, z_star)
    m00, m10, m01 = m.m00, m.m10, m.m01
    xg, yg = m10 / m00, m01 / m00
    an = z_star * math.sqrt(a_star / m00)
    J = np.zeros((4, 6))
    # a_n = z* sqrt(a*) m00^(-1/2);  x_n = a_n m10 / m00
    J[2, 0] = -0.5 * an / m00
    J[0, 0] = -1.5 * an * xg / m00
    J[0, 1] = an / m00
    J[1, 0] = -1.5 * an * yg / m00
    J[1, 2] = an / m00
    # central moments over the raw ones
    d_mu20 = np.array([xg * xg, -2 * xg, 0, 1, 0, 0])
    d_mu02 = np.array([yg * yg, 0, -2 * yg, 0, 0, 1])
    d_mu11 = np.array([xg * yg, -yg, -xg, 0, 1, 0])
    D, N = m.mu20 - m.mu02, 2.0 * m.mu11
    r2 = D * D + N * N
    if r2 <= (1e-8 * (m.mu20 + m.mu02)) ** 2:  # no orientation (up to round-off)
        J[3] = np.nan
    else:  # alpha = 1/2 atan2(N, D)
        J[3] = 0.5 * (D * 2.0 * d_mu11 - N * (d_mu20 - d_mu02)) / r2
    return J


def moment_interaction(
    m: Moments,
    a_star: float,
    z_star: float,
    plane: tuple[float, float, float] | None = None,
) -> np.ndarray:
    """Interaction matrix (4, 6) of (x_n, y_n, a_n, alpha) over the camera twist
    (v_x, v_y, v_z, w_x, w_y, w_z) in the camera frame. ``plane`` = (A, B, C) with
    ``1/Z = A x + B y + C`` [1/m]; default: parallel to the image at the depth the
    normalised area implies, ``(0, 0, 1 / (z_star sqrt(a_star / m00)))``. The alpha row
    is NaN when alpha is undefined (check :func:`alpha_observable` first)."""
    if plane is None:
        plane = (0.0, 0.0, 1.0 / (z_star * math.sqrt(a_star / m.m00)))
    plane = tuple(float(p) for p in plane)  # type: ignore[assignment]
    if len(plane) != 3 or not all(math.isfinite(p) for p in plane):
        raise ValueError(f"plane must be 3 finite numbers (A, B, C) [1/m], got {plane}")
    Lm = np.vstack([raw_interaction(m, i, j, plane) for i, j in _RAW])
    return feature_jacobian(m, a_star, z_star) @ Lm
