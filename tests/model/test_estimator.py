"""Estimator: regressor identities checked numerically; convergence with excitation."""

import numpy as np
import pytest

from qpservo.model import camera, estimator
from qpservo.settings.controller import EstimatorSettings


def setup(seed):
    rng = np.random.default_rng(seed)
    cam = camera.look_at(np.array([-0.9, 0.2, 0.7]), np.array([0.0, 0.0, 0.05]), f_px=700)
    nom = camera.perturbed(cam, seed=seed, focal_error=0.3, rotation_deg=15, translation_m=0.1)
    return rng, cam.M, nom.M


@pytest.mark.parametrize("seed", range(5))
def test_projection_error_is_linear_in_parameter_error(seed):
    rng, M, _ = setup(seed)
    p = rng.normal(scale=0.1, size=3)
    y = camera.project(M, p)
    assert np.allclose(estimator.projection_error(M, p, y), 0.0, atol=1e-9)
    # e(M_hat) = e(M + dM) depends only on dM, linearly: e(M + a dM1 + b dM2) = a e1 + b e2
    dM1, dM2 = rng.normal(size=(3, 4)), rng.normal(size=(3, 4))
    a, b = rng.normal(size=2)
    e1 = estimator.projection_error(M + dM1, p, y)
    e2 = estimator.projection_error(M + dM2, p, y)
    e12 = estimator.projection_error(M + a * dM1 + b * dM2, p, y)
    np.testing.assert_allclose(e12, a * e1 + b * e2, rtol=1e-9, atol=1e-9)
    W = estimator.projection_regressor(p, y)
    np.testing.assert_allclose(W @ (M + dM1).ravel(), e1, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_lyapunov_regressor_identity(seed):
    """Y vec(M_hat - M) == dy^T K ((D_hat - D) + 1/2 dy (p3_hat - p3)^T) p_dot, computed
    from the interaction matrices directly."""
    rng, M, M_hat = setup(seed)
    M_hat = camera.normalise(M_hat)
    p = rng.normal(scale=0.1, size=3)
    y = camera.project(M, p)
    dy = rng.normal(scale=50, size=2)
    K = np.diag(rng.uniform(0.5, 2, size=2))
    pd = rng.normal(size=3)
    Y = estimator.lyapunov_regressor(y, dy, K, pd)
    lhs = Y @ (M_hat - M).ravel()
    dD = camera.interaction(M_hat, y) - camera.interaction(M, y)
    rhs = dy @ K @ (dD + 0.5 * np.outer(dy, M_hat[2, :3] - M[2, :3])) @ pd
    assert lhs == pytest.approx(rhs, rel=1e-9, abs=1e-6)


def _excite(est, M, rng, n, noise):
    for _ in range(n):
        p = rng.uniform(-0.1, 0.1, size=3) + np.array([0, 0, 0.1])
        est.update(p, camera.project(M, p) + rng.normal(scale=noise, size=2))


def test_rls_converges_up_to_scale_with_excitation():
    rng, M, M0 = setup(11)
    est = estimator.ProjectionEstimator(M0, EstimatorSettings(method="rls"))
    e0 = camera.relative_error(est.M, M)
    _excite(est, M, rng, 300, 0.1)
    e1 = camera.relative_error(est.M, M)
    assert e0 > 0.1
    assert e1 < 5e-3, (e0, e1)
    assert np.linalg.norm(est.M[2, :3]) == pytest.approx(1.0)


def test_gradient_reduces_error_with_excitation():
    rng, M, M0 = setup(12)
    est = estimator.ProjectionEstimator(M0, EstimatorSettings(method="gradient", window=50))
    e0 = camera.relative_error(est.M, M)
    _excite(est, M, rng, 600, 0.1)
    e1 = camera.relative_error(est.M, M)
    assert e1 < 0.5 * e0, (e0, e1)


def test_depth_stays_positive_and_bad_input_is_rejected():
    rng, M, M0 = setup(13)
    est = estimator.ProjectionEstimator(M0)
    _excite(est, M, rng, 50, 5.0)  # very noisy
    p = np.array([0.0, 0.0, 0.1])
    assert camera.depth(est.M, p) > 0
    with pytest.raises(ValueError, match="finite"):
        estimator.ProjectionEstimator(np.zeros((3, 3)))
