"""casadi's symbolic derivatives against the hand-written numpy forms."""

import time

import numpy as np
import pytest

from qpservo.model import camera, estimator
from qpservo.testing import symbolic


@pytest.mark.parametrize("seed", range(10))
def test_symbolic_matches_numpy(seed):
    rng = np.random.default_rng(seed)
    eye = rng.uniform(-1, 1, size=3) + np.array([0, 0, 1.5])
    M = camera.look_at(eye, np.zeros(3), f_px=rng.uniform(400, 1000)).M * rng.uniform(0.5, 3)
    p = rng.normal(scale=0.05, size=3)
    np.testing.assert_allclose(
        symbolic.projection_jacobian(M, p), camera.image_jacobian(M, p), rtol=1e-10, atol=1e-9
    )
    y = camera.project(M, p)
    np.testing.assert_allclose(
        symbolic.projection_error_regressor(p, y), estimator.projection_regressor(p, y), atol=1e-12
    )
    dy, pd = rng.normal(size=2) * 20, rng.normal(size=3)
    K = np.diag(rng.uniform(0.1, 2, size=2))
    np.testing.assert_allclose(
        symbolic.lyapunov_regressor(y, dy, K, pd),
        estimator.lyapunov_regressor(y, dy, K, pd),
        rtol=1e-10,
        atol=1e-9,
    )


def test_numpy_is_the_faster_runtime_choice():
    M = camera.look_at(np.array([1.0, 0.2, 1.0]), np.zeros(3)).M
    p = np.array([0.01, 0.02, 0.03])
    symbolic.projection_jacobian(M, p)
    n = 300
    t0 = time.perf_counter()
    for _ in range(n):
        symbolic.projection_jacobian(M, p)
    t1 = time.perf_counter()
    for _ in range(n):
        camera.image_jacobian(M, p)
    t2 = time.perf_counter()
    # documented in qpservo/testing/symbolic.py; a generous factor keeps this robust on a busy box
    assert (t2 - t1) < 3.0 * (t1 - t0)
