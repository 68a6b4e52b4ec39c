"""casadi derivations of the camera model, used to check the hand-written numpy forms.

Derived once, symbolically, from the projection ``y = M x / (m3 . x)`` alone:

* :func:`projection_jacobian` -- ``dy/dp`` (2, 3) by automatic differentiation; the numpy
  :func:`qpservo.model.camera.image_jacobian` must equal it (``D(y) / z``).
* :func:`projection_error_regressor` -- ``d e / d vec(M)`` (2, 12) of the projection error
  ``e = (M[:2] - y m3^T) x``; must equal :func:`qpservo.model.estimator.projection_regressor`.
* :func:`lyapunov_regressor` -- ``d/d vec(M)`` of the scalar ``dy^T K (D_M(y) + 1/2 dy m3^T)
  p_dot``; must equal :func:`qpservo.model.estimator.lyapunov_regressor`.

At run time the numpy forms are used: a casadi ``Function`` call costs ~5-10 us of call
overhead per evaluation, more than the numpy expressions on these 2x3 / 2x12 sizes
(measured in tests/model/test_symbolic.py).
"""

from __future__ import annotations

from functools import cache

import casadi as ca
import numpy as np


def _M_sym():
    th = ca.SX.sym("theta", 12)  # row-major vec(M)
    M = ca.reshape(th, 4, 3).T
    return th, M


@cache
def _proj_fun() -> ca.Function:
    th, M = _M_sym()
    p = ca.SX.sym("p", 3)
    x = ca.vertcat(p, 1)
    h = M @ x
    y = h[:2] / h[2]
    return ca.Function("dy_dp", [th, p], [ca.jacobian(y, p)])


@cache
def _err_fun() -> ca.Function:
    th, M = _M_sym()
    p = ca.SX.sym("p", 3)
    y = ca.SX.sym("y", 2)
    x = ca.vertcat(p, 1)
    e = M[:2, :] @ x - y * (M[2, :] @ x)
    return ca.Function("de_dtheta", [th, p, y], [ca.jacobian(e, th)])


@cache
def _lyap_fun() -> ca.Function:
    th, M = _M_sym()
    y = ca.SX.sym("y", 2)
    dy = ca.SX.sym("dy", 2)
    K = ca.SX.sym("K", 2, 2)
    pd = ca.SX.sym("pd", 3)
    D = M[:2, :3] - y @ M[2, :3]
    s = dy.T @ K @ (D + 0.5 * dy @ M[2, :3]) @ pd
    return ca.Function("dY_dtheta", [th, y, dy, K, pd], [ca.jacobian(s, th)])


def projection_jacobian(M: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``dy/dp`` (2, 3) of the projection, by casadi AD."""
    return np.array(_proj_fun()(M.ravel(), p))


def projection_error_regressor(p: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``de/dvec(M)`` (2, 12), by casadi AD (independent of ``M``: ``e`` is linear)."""
    return np.array(_err_fun()(np.ones(12), p, y))


def lyapunov_regressor(y, dy, K, p_dot) -> np.ndarray:
    """The paper's regressor ``Y`` (12,) as the gradient of ``dy^T K (D + dy m3^T / 2) p_dot``."""
    return np.array(_lyap_fun()(np.ones(12), y, dy, K, p_dot)).ravel()
