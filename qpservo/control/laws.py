"""Nominal (unconstrained) servo laws. Each returns the peg point's desired Cartesian
velocity ``p_dot`` (3,) [m/s]; :func:`joint_velocity` maps it to joints with the
orientation held.

* :func:`adaptive_stereo` -- the seed paper's eq. 21 with the estimated matrices:
  ``p_dot = -sum_c (D_hat_c(y_c)^T + 1/2 p3_hat_c dy_c^T) K dy_c``.
* :func:`calibrated_ibvs` -- the classical calibrated IBVS baseline with the true matrices
  and the true depth: ``p_dot = -lambda L^+ dy`` with the stacked ``L = [D_c / z_c]``.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from qpservo.model.camera import depth, interaction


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
    out = np.zeros(3)
    for side, M in Ms.items():
        dy = np.asarray(y[side], float) - np.asarray(y_star[side], float)
        if mask is not None and side in mask:
            dy = dy * mask[side]
        D = interaction(M, y[side])
        Kdy = K @ dy
        out -= D.T @ Kdy + 0.5 * M[2, :3] * (dy @ Kdy)
    return out if metric is None else metric @ out


def gauss_newton_metric(
    Ms: Mapping[str, np.ndarray], y: Mapping[str, np.ndarray], p: np.ndarray, *, eps: float = 1e-3
) -> np.ndarray:
    """``Lambda = (sum_c D_c^T D_c / z_c + eps * tr/3 I)^-1`` (3, 3), so that with ``K = k I``
    the adaptive law's closed-loop rate is about ``k`` [1/s] in every direction."""
    S = np.zeros((3, 3))
    for side, M in Ms.items():
        D = interaction(M, y[side])
        S += D.T @ D / max(depth(M, p), 1e-6)
    S[np.diag_indices(3)] += eps * np.trace(S) / 3.0
    return np.linalg.inv(S)


def calibrated_ibvs(
    Ms_true: Mapping[str, np.ndarray],
    p: np.ndarray,
    y: Mapping[str, np.ndarray],
    y_star: Mapping[str, np.ndarray],
    gain: float,
    *,
    mask: Mapping[str, np.ndarray] | None = None,
) -> np.ndarray:
    """Classical IBVS ``-gain L^+ dy`` (3,) [m/s] with the true ``M`` and true depth at ``p``."""
    Ls, es = [], []
    for side, M in Ms_true.items():
        dy = np.asarray(y[side], float) - np.asarray(y_star[side], float)
        if mask is not None and side in mask:
            dy = dy * mask[side]
        Ls.append(interaction(M, y[side]) / depth(M, p))
        es.append(dy)
    L = np.vstack(Ls)
    return -gain * np.linalg.lstsq(L, np.concatenate(es), rcond=None)[0]


def normalised_gain(
    Ms: Mapping[str, np.ndarray], y: Mapping[str, np.ndarray], p: np.ndarray, gain: float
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
    if J_w is not None and J_w.any():
        J = np.concatenate([J_p, J_w])
        t = np.zeros(6)
        t[:3] = p_dot
    else:
        J, t = J_p, p_dot
    JJt = J @ J.T
    JJt.flat[:: JJt.shape[0] + 1] += damping
    return J.T @ np.linalg.solve(JJt, t)
