"""Online estimation of a camera's projection matrix ``M`` (3, 4) from one tracked point.

Data: the kinematic point ``p`` (3,) from the robot model and its measured pixel ``y`` (2,).
For the true ``M`` the *projection error* ``e = (M[:2] - y m3^T) [p; 1]`` is zero and it is
linear in ``M``; ``e = z_hat (y_hat - y)`` is the pixel error times the estimated depth.

Two methods (``EstimatorSettings.method``):

``gradient``  the seed paper's adaptation law (eqs. 17, 18, 22): the Lyapunov term
              ``Gamma^-1 Y^T`` plus a normalised gradient step on ``sum_j ||e_j||^2`` over a
              window of past samples (each sample's step normalised block-wise: ``||x||^2``
              for the rows m1, m2 and ``(1 + ||y||^2) ||x||^2`` for m3);
              ``||p3|| = 1`` after every update.
``rls``       recursive least squares of the same projection-error equations, written in
              coordinates centred on the first sample ``p_ref`` with the scale fixed by
              ``m'34 = 1`` (the depth of ``p_ref``, positive because the point is visible), with
              a Gaussian prior around the initial guess. Measured better
              (benchmarks/servo_bench.py).

A single point only excites the estimate along its trajectory: directions of ``M`` that the
motion does not reveal stay at the prior. :meth:`ProjectionEstimator.excitation` reports the
spread of the samples so a caller can tell.
"""

from __future__ import annotations

import math

import numpy as np

from qpservo.model.camera import depth, normalise
from qpservo.settings.controller import EstimatorSettings


def projection_error(M: np.ndarray, p: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``e = (M[:2] - y m3^T) [p; 1]`` (2,): zero for the true ``M``, linear in ``M``."""
    x = np.append(p, 1.0)
    return M[:2] @ x - y[:2] * (M[2] @ x)


def projection_regressor(p: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``W`` (2, 12) with ``projection_error(M, p, y) == W @ M.ravel()`` (row-major vec)."""
    x = np.append(p, 1.0)
    W = np.zeros((2, 12))
    W[0, 0:4] = x
    W[1, 4:8] = x
    W[0, 8:12] = -y[0] * x
    W[1, 8:12] = -y[1] * x
    return W


def lyapunov_regressor(
    y: np.ndarray, dy: np.ndarray, K: np.ndarray, p_dot: np.ndarray
) -> np.ndarray:
    """The paper's regressor ``Y`` (12,) (row-major vec of ``M``), defined by
    ``Y @ vec(M) = dy^T K (D_M(y) + 1/2 dy m3^T) p_dot`` where ``D_M`` uses the first three
    columns of ``M``. Linear in ``M``, so ``Y @ vec(M_hat - M)`` is the error term of
    ``dV/dt`` that the adaptation law ``d theta/dt = Gamma^-1 Y^T`` cancels."""
    k = K @ dy
    Y = np.zeros(12)
    Y[0:3] = k[0] * p_dot
    Y[4:7] = k[1] * p_dot
    Y[8:11] = (-(k @ y[:2]) + 0.5 * (dy @ k)) * p_dot
    return Y


_ONE = np.ones(1)
_ONE.setflags(write=False)


def _rls_regressor(d: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``Phi`` (2, 11): the centred projection-error rows of the point ``d = p - p_ref`` (3,)
    [m] seen at the pixel ``y`` (2,) [px] (``e = y - Phi theta`` with ``m'34 = 1``)."""
    dx, dy, dz = d.tolist()
    u, v = y.tolist()
    nu, nv = -u, -v
    return np.array(
        [
            [dx, dy, dz, 1.0, 0.0, 0.0, 0.0, 0.0, nu * dx, nu * dy, nu * dz],
            [0.0, 0.0, 0.0, 0.0, dx, dy, dz, 1.0, nv * dx, nv * dy, nv * dz],
        ]
    )


def _read_only(M: np.ndarray) -> np.ndarray:
    M.setflags(write=False)
    return M


class ProjectionEstimator:
    """Estimate of one camera's ``M``; call :meth:`update` once per tick.

    ``M0`` (3, 4) is the rough nominal guess (never the simulator's truth).
    """

    def __init__(self, M0: np.ndarray, settings: EstimatorSettings | None = None) -> None:
        M0 = np.asarray(M0, dtype=float)
        if M0.shape != (3, 4) or not np.all(np.isfinite(M0)):
            raise ValueError(
                f"initial projection matrix must be a finite (3, 4) array, got {M0.shape}"
            )
        self.settings = settings or EstimatorSettings()
        self._M = _read_only(normalise(M0))
        s = self.settings
        self._win_x = np.zeros((s.window, 4))
        self._win_y = np.zeros((s.window, 2))
        self._win_n = 0
        self._win_i = 0
        self._last_p: list[float] | None = None  # the last sample's point [m]
        self._samples = 0
        self._all_p: list[np.ndarray] = []
        # rls state (in centred coordinates, 11 parameters)
        self._p_ref: np.ndarray | None = None
        self._theta: np.ndarray | None = None
        self._P: np.ndarray | None = None
        self._prior_rel_std: float | None = None  # a reopen()'s prior (None: the settings')

    # ------------------------------------------------------------------ public
    @property
    def M(self) -> np.ndarray:
        """Current estimate (3, 4) with ``||p3|| = 1`` (read-only; a new array after every
        accepted update, so a reference kept by a caller never changes)."""
        return self._M

    @property
    def samples(self) -> int:
        """Number of samples used so far."""
        return self._samples

    def reopen(self, *, prior_rel_std: float | None = None) -> None:
        """Forget what was learned about the camera but keep the current estimate as the
        new start (the camera moved): the RLS prior (relative std ``prior_rel_std``,
        default the settings') is set again around the current ``M`` at the next sample,
        the gradient window is emptied."""
        self._p_ref = self._theta = self._P = None
        self._win_n = self._win_i = 0
        self._last_p = None
        self._prior_rel_std = prior_rel_std

    def shift_image(self, shift_px: np.ndarray, *, prior_rel_std: float = 0.05) -> None:
        """The camera moved so that the work area's image moved by ``shift_px`` (2,) [px]
        (a small pan or shift): ``M <- [[I, d], [0, 1]] M``, then :meth:`reopen` with a
        tight prior (the translated estimate is close to the moved camera)."""
        d = np.asarray(shift_px, float)[:2]
        T = np.eye(3)
        T[:2, 2] = d
        self._M = _read_only(normalise(T @ self._M))
        self.reopen(prior_rel_std=prior_rel_std)

    def excitation(self) -> np.ndarray:
        """Singular values (3,) [m] of the spread of the sampled points: a near-zero value
        means the trajectory is (close to) planar/linear and some of ``M`` is unobserved."""
        if len(self._all_p) < 2:
            return np.zeros(3)
        P = np.asarray(self._all_p)
        return np.linalg.svd(P - P.mean(axis=0), compute_uv=False)[:3] / np.sqrt(len(P))

    def update(
        self,
        p: np.ndarray,
        y: np.ndarray,
        *,
        dt: float = 0.0,
        p_dot: np.ndarray | None = None,
        dy: np.ndarray | None = None,
        K: np.ndarray | None = None,
    ) -> np.ndarray:
        """Fold in the sample (kinematic point ``p`` (3,) [m], measured pixel ``y`` (2,)).

        ``p_dot`` (3,) [m/s], ``dy`` (2,) [px] and the gain ``K`` (2, 2) feed the paper's
        Lyapunov term (gradient method, when ``lyapunov_rate > 0``). Returns the new ``M``.
        """
        s = self.settings
        if s.method == "none":
            return self._M
        p = np.asarray(p, float)
        y = np.asarray(y, float)[:2]
        if p.shape != (3,) or y.shape != (2,):
            raise ValueError(f"a sample is a point (3,) and a pixel (2,), got {p.shape}, {y.shape}")
        # plain floats: the common tick (no new sample) is a few scalar operations
        px, py, pz = pl = p.tolist()
        u, v = y.tolist()
        if not math.isfinite(px + py + pz + u + v):  # a NaN or inf anywhere
            return self._M
        last = self._last_p
        if last is None:
            new_sample = True
        else:
            dx, dy_, dz = px - last[0], py - last[1], pz - last[2]
            new_sample = math.sqrt(dx * dx + dy_ * dy_ + dz * dz) >= s.min_spacing_m
        if new_sample:
            self._last_p = pl
            self._samples += 1
            if len(self._all_p) < 4096:
                self._all_p.append(p.copy())
        if s.method == "rls":
            if new_sample:
                self._rls_update(p, y)
        else:
            self._gradient_update(p, y, new_sample, dt, p_dot, dy, K)
        return self._M

    # ------------------------------------------------------------------ gradient
    def _gradient_update(self, p, y, new_sample, dt, p_dot, dy, K) -> None:
        s = self.settings
        theta = self._M.ravel().copy()
        if (
            s.lyapunov_rate > 0
            and p_dot is not None
            and dy is not None
            and K is not None
            and dt > 0
        ):
            Y = lyapunov_regressor(y, np.asarray(dy, float), K, np.asarray(p_dot, float))
            theta += s.lyapunov_rate * dt * Y
        if new_sample:
            i = self._win_i
            self._win_x[i, :3] = p
            self._win_x[i, 3] = 1.0
            self._win_y[i] = y
            self._win_i = (i + 1) % s.window
            self._win_n = min(self._win_n + 1, s.window)
        n = self._win_n
        if n and s.projection_rate > 0:
            X = self._win_x[:n]
            Yp = self._win_y[:n]
            M = theta.reshape(3, 4)
            z = X @ M[2]
            E = X @ M[:2].T - Yp * z[:, None]  # (n, 2)
            # per-sample normalisation, block-wise (Jacobi): the m1/m2 rows see ||x||^2,
            # the m3 row sees ||y||^2 ||x||^2 (a single (1+||y||^2)||x||^2 crawls on m1/m2)
            xx = np.sum(X**2, axis=1)
            yy = np.sum(Yp**2, axis=1)
            g = np.empty((3, 4))
            g[0] = (E[:, 0] / xx) @ X
            g[1] = (E[:, 1] / xx) @ X
            g[2] = -(np.sum(E * Yp, axis=1) / ((1.0 + yy) * xx)) @ X
            theta -= (s.projection_rate / n) * g.ravel()
        self._accept(theta.reshape(3, 4), p)

    def _accept(self, M_new: np.ndarray, p: np.ndarray) -> None:
        n3 = np.linalg.norm(M_new[2, :3])
        if not np.all(np.isfinite(M_new)) or n3 <= 1e-12:
            return
        M_new = M_new / n3
        if depth(M_new, p) < self.settings.min_depth_m:
            return  # would put the point behind (or at) the camera: keep the old estimate
        self._M = _read_only(M_new)

    # ------------------------------------------------------------------ rls
    def _rls_init(self, p: np.ndarray) -> None:
        s = self.settings
        T = np.eye(4)
        T[:3, 3] = p
        Mc = self._M @ T  # centred: Mc @ [p - p_ref; 1] == M @ [p; 1]
        Mc = Mc / Mc[2, 3]  # m'34 = 1 (depth of p_ref > 0 for a sensible guess)
        self._p_ref = p.copy()
        self._theta = np.concatenate([Mc[0], Mc[1], Mc[2, :3]])
        rel = s.prior_rel_std if self._prior_rel_std is None else self._prior_rel_std
        std = np.empty(11)
        std[0:3] = rel * np.linalg.norm(Mc[0, :3])
        std[4:7] = rel * np.linalg.norm(Mc[1, :3])
        # the image position of p_ref is measured: its prior is loose
        std[3] = std[7] = max(1.0, rel * np.hypot(Mc[0, 3], Mc[1, 3]))
        std[8:11] = rel * np.linalg.norm(Mc[2, :3])
        self._P = np.diag(std**2)

    def _rls_update(self, p: np.ndarray, y: np.ndarray) -> None:
        s = self.settings
        if self._p_ref is None:
            if depth(self._M, p) <= 0:
                raise ValueError(
                    "initial camera guess puts the tracked point behind the camera; "
                    "check the nominal camera setting"
                )
            self._rls_init(p)
        assert self._theta is not None and self._P is not None and self._p_ref is not None
        d = p - self._p_ref
        th = self._theta
        Phi = _rls_regressor(d, y)
        zc = 1.0 + float(np.dot(th[8:11], d))  # depth relative to p_ref's
        r2 = (s.pixel_noise_px * max(zc, 1e-3)) ** 2
        P = self._P
        if s.forgetting < 1.0:
            P = P / s.forgetting
        PPt = np.dot(P, Phi.T)  # (11, 2)
        (s00, s01), (s10, s11) = np.dot(Phi, PPt).tolist()
        a, b, c, dd = s00 + r2, s01, s10, s11 + r2
        det = a * dd - b * c
        Sinv = np.array([[dd / det, -b / det], [-c / det, a / det]])
        G = np.dot(PPt, Sinv)  # (11, 2) gain
        th_new = th + np.dot(G, y - np.dot(Phi, th))
        P_new = P - np.dot(G, PPt.T)
        P_new += P_new.T
        P_new *= 0.5
        # back to base coordinates: M = Mc @ [[I, -p_ref], [0, 1]], then ||p3|| = 1
        M_new = np.concatenate((th_new, _ONE)).reshape(3, 4)  # Mc (m'34 = 1)
        M_new[:, 3] -= np.dot(M_new[:, :3], self._p_ref)
        p3 = th_new[8:11]
        n3 = math.sqrt(np.dot(p3, p3))
        M_new /= n3
        if not math.isfinite(n3) or n3 <= 0 or depth(M_new, p) < s.min_depth_m:
            return
        self._theta = th_new
        self._P = P_new
        self._M = _read_only(M_new)
