"""Nominal (unconstrained) servo laws. Each returns the peg point's desired Cartesian
velocity ``p_dot`` (3,) [m/s]; :func:`joint_velocity` maps it to joints with the
orientation held.

* :func:`adaptive_stereo` -- the seed paper's eq. 21 with the estimated matrices:
  ``p_dot = -sum_c (D_hat_c(y_c)^T + 1/2 p3_hat_c dy_c^T) K dy_c``; the controller tick
  calls its core :func:`eq21_sum` with the interaction matrices it has already computed.
* :func:`calibrated_ibvs` -- the classical calibrated IBVS baseline with the true matrices
  and the true depth: ``p_dot = -lambda L^+ dy`` with the stacked ``L = [D_c / z_c]``.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import lru_cache

import numpy as np
from scipy.linalg import lapack

from qpservo.model.camera import depth, interaction

_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)
_HALF2 = np.full(2, 0.5)  # (a @ _HALF2) == 0.5 * (a0 + a1) exactly
_HALF2.setflags(write=False)


def image_errors(
    y: Mapping[str, np.ndarray],
    y_star: Mapping[str, np.ndarray],
    mask: Mapping[str, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """``dy_c = (y_c - y*_c) * mask_c`` (2,) [px] per view of ``y``."""
    dy = {k: np.asarray(y[k], float)[:2] - np.asarray(y_star[k], float)[:2] for k in y}
    if mask is not None:
        dy = {k: v * mask[k] if k in mask else v for k, v in dy.items()}
    return dy


def eq21_sum(D: np.ndarray, p3: np.ndarray, dy: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``w = -sum_c (D_c^T + 1/2 p3_c dy_c^T) K dy_c`` (3,) [m/s]: eq. 21 before its metric.

    Views stacked on the first axis: ``D`` (c, 2, 3) depth-independent interaction at the
    measured pixels, ``p3`` (c, 3) the third rows' left blocks of the (estimated) matrices,
    ``dy`` (c, 2) image errors [px]; ``K`` (2, 2)."""
    Kdy = dy @ K.T  # (c, 2)
    # sum_c D_c^T K dy_c, plus 1/2 dy_c^T K dy_c per view times p3_c
    return -(np.dot(Kdy.reshape(-1), D.reshape(-1, 3)) + np.dot(np.dot(dy * Kdy, _HALF2), p3))


def _stack(
    Ms: Mapping[str, np.ndarray], y: Mapping[str, np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """``D`` (c, 2, 3) and ``p3`` (c, 3) of the views of ``Ms``, in its order."""
    D = np.array([interaction(M, y[k]) for k, M in Ms.items()])
    return D, np.array([M[2, :3] for M in Ms.values()])


def adaptive_stereo(
    Ms: Mapping[str, np.ndarray],
    y: Mapping[str, np.ndarray],
    y_star: Mapping[str, np.ndarray],
    K: np.ndarray,
    *,
    mask: Mapping[str, np.ndarray] | None = None,
    metric: np.ndarray | None = None,
) -> np.ndarray:
    """Eq. 21: ``-Lambda sum_c (D_hat_c^T + 1/2 p3_hat_c dy_c^T) K dy_c`` (3,) [m/s].

    ``Ms[side]`` (3, 4) estimates, ``y``/``y_star`` (2,) measured/desired pixels, ``K`` (2, 2)
    gain; ``mask[side]`` (2,) zeroes error components (e.g. servo ``u`` only).

    ``metric`` ``Lambda`` (3, 3) positive definite, default identity (the paper's law). With
    the Lyapunov function of eq. 19, ``dV/dt = w^T p_dot - Y theta_tilde`` where ``w`` is the
    sum above and ``Y`` is built from the *actual* ``p_dot``; so ``p_dot = -Lambda w`` gives
    ``dV/dt = -w^T Lambda w <= 0`` for any positive definite ``Lambda`` once the adaptation
    cancels ``Y theta_tilde``. :func:`gauss_newton_metric` picks the ``Lambda`` that makes
    the rate uniform in 3-D (the transpose law is slow along the stereo depth direction)."""
    D, p3 = _stack(Ms, y)
    dy = image_errors({k: y[k] for k in Ms}, y_star, mask)
    w = eq21_sum(D, p3, np.array([dy[k] for k in Ms]), K)
    return w if metric is None else metric @ w


def gauss_newton_matrix(
    D: np.ndarray, z: np.ndarray, *, eps: float = 1e-3, D_over_z: np.ndarray | None = None
) -> np.ndarray:
    """``S = sum_c D_c^T D_c / z_c + eps * tr/3 I`` (3, 3) for ``D`` (c, 2, 3) and depths
    ``z`` (c,) [m]; the Gauss-Newton metric is ``S^-1``. ``D_over_z``: ``D / z`` (c, 2, 3)
    when the caller has it already (the tick does: its image Jacobians are ``D / z J_p``)."""
    Dz = D / z[:, None, None] if D_over_z is None else D_over_z
    S = np.dot(D.reshape(-1, 3).T, Dz.reshape(-1, 3))
    S.ravel()[::4] += eps * S.trace() / 3.0  # the diagonal (S is a new C-ordered array)
    return S


def gauss_newton_metric(
    Ms: Mapping[str, np.ndarray], y: Mapping[str, np.ndarray], p: np.ndarray, *, eps: float = 1e-3
) -> np.ndarray:
    """``Lambda = (sum_c D_c^T D_c / z_c + eps * tr/3 I)^-1`` (3, 3), so that with ``K = k I``
    the adaptive law's closed-loop rate is about ``k`` [1/s] in every direction."""
    D, _ = _stack(Ms, y)
    z = np.array([max(depth(M, p), 1e-6) for M in Ms.values()])
    return np.linalg.inv(gauss_newton_matrix(D, z, eps=eps))


def solve_spd(S: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``S^-1 w`` for a symmetric positive definite ``S`` (Cholesky, LAPACK ``posv``)."""
    _, x, info = lapack.dposv(S, w)
    if info != 0:
        raise np.linalg.LinAlgError(f"matrix not positive definite (LAPACK posv info {info})")
    return x


def calibrated_ibvs(
    Ms_true: Mapping[str, np.ndarray],
    p: np.ndarray,
    y: Mapping[str, np.ndarray],
    y_star: Mapping[str, np.ndarray],
    *,
    gain: float,
    mask: Mapping[str, np.ndarray] | None = None,
) -> np.ndarray:
    """Classical IBVS ``-gain L^+ dy`` (3,) [m/s] with the true ``M`` and true depth at ``p``."""
    dy = image_errors({k: y[k] for k in Ms_true}, y_star, mask)
    L = np.vstack([interaction(M, y[k]) / depth(M, p) for k, M in Ms_true.items()])
    e = np.concatenate([dy[k] for k in Ms_true])
    return -gain * np.linalg.lstsq(L, e, rcond=None)[0]


def normalised_gain(
    Ms: Mapping[str, np.ndarray], y: Mapping[str, np.ndarray], p: np.ndarray, *, gain: float
) -> np.ndarray:
    """``K = k I`` (2, 2) such that the adaptive law's mean closed-loop rate is about
    ``gain`` [1/s]: ``k = gain / (trace(sum_c D_c^T D_c / z_c) / 3)``."""
    S = np.zeros((3, 3))
    for side, M in Ms.items():
        D = interaction(M, y[side])
        S += D.T @ D / max(depth(M, p), 1e-6)
    return (gain / (np.trace(S) / 3.0)) * np.eye(2)


def joint_velocity(
    p_dot: np.ndarray, J_p: np.ndarray, J_w: np.ndarray | None = None, *, damping: float = 1e-6
) -> np.ndarray:
    """Joint velocity (n,) realising ``p_dot`` (3,) with zero angular velocity when ``J_w``
    (3, n) is given (damped least squares on the stacked ``[J_p; J_w]``), else ``J_p^+ p_dot``."""
    if J_w is not None:
        return held_joint_velocity(p_dot, np.concatenate([J_p, J_w]), damping=damping)
    return _damped_least_squares(J_p, p_dot, damping)


def held_joint_velocity(
    p_dot: np.ndarray, J: np.ndarray, *, damping: float = 1e-6, omega: np.ndarray | None = None
) -> np.ndarray:
    """:func:`joint_velocity` with the orientation held, given the stacked Jacobian
    ``J = [J_p; J_w]`` (6, n) (as the one-pass kinematics returns it); ``omega`` (3,)
    [rad/s] an angular velocity to realise instead of zero (the yaw servo's)."""
    w = _ZERO3 if omega is None else omega
    return _damped_least_squares(J, np.concatenate((p_dot, w)), damping)


def yaw_rate(yaw_rad: float, *, gain: float, max_rate_rad_s: float) -> float:
    """The yaw servo's rate about the hole's axis [rad/s]: ``-gain * yaw``, clipped to
    ``max_rate_rad_s``. The feature is the measured relative yaw ``psi`` (peg minus opening,
    about the axis); its interaction with the angular velocity ``w`` is ``dpsi/dt = a . w``
    (a rotation about the axis through the peg point, known kinematics), so the rate gives
    ``dpsi/dt = -gain psi`` until the clip."""
    r = -gain * float(yaw_rad)
    return max(-max_rate_rad_s, min(max_rate_rad_s, r))


def _damped_least_squares(J: np.ndarray, t: np.ndarray, damping: float) -> np.ndarray:
    """``J^T (J J^T + damping I)^-1 t`` (n,) for ``J`` (m, n), ``t`` (m,)."""
    return np.dot(J.T, solve_spd(np.dot(J, J.T) + _scaled_identity(J.shape[0], damping), t))


@lru_cache(maxsize=16)
def _scaled_identity(m: int, scale: float) -> np.ndarray:
    """``scale * I`` (m, m), read-only (adding it changes only the diagonal, exactly)."""
    a = scale * np.eye(m)
    a.setflags(write=False)
    return a
