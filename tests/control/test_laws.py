"""The laws the tick runs, against independent per-view formulas and the recorded commands."""

from pathlib import Path

import numpy as np
import pytest

from qpservo.control import laws
from qpservo.model.camera import depth, interaction, look_at, project
from qpservo.testing import ur3e_loop

ROOT = Path(__file__).resolve().parents[2]


def _views(seed):
    rng = np.random.default_rng(seed)
    cams = {
        s: look_at(rng.normal(size=3) + [0, 0, 1.5], rng.normal(scale=0.05, size=3), f_px=600)
        for s in ("left", "right")
    }
    Ms = {s: c.M for s, c in cams.items()}
    p = rng.normal(scale=0.05, size=3)
    y = {s: project(M, p) for s, M in Ms.items()}
    y_star = {s: y[s] + rng.normal(scale=20, size=2) for s in Ms}
    return Ms, p, y, y_star


@pytest.mark.parametrize("seed", range(5))
def test_eq21_core_equals_the_per_view_sum(seed):
    Ms, p, y, y_star = _views(seed)
    K = np.array([[0.7, 0.1], [0.1, 0.5]])
    expected = np.zeros(3)
    for s, M in Ms.items():  # eq. 21 written out view by view
        dy = y[s] - y_star[s]
        expected -= (interaction(M, y[s]).T + 0.5 * np.outer(M[2, :3], dy)) @ K @ dy
    np.testing.assert_allclose(laws.adaptive_stereo(Ms, y, y_star, K), expected, atol=1e-12)
    D = np.array([interaction(M, y[s]) for s, M in Ms.items()])
    p3 = np.array([M[2, :3] for M in Ms.values()])
    dY = np.array([y[s] - y_star[s] for s in Ms])
    np.testing.assert_allclose(laws.eq21_sum(D, p3, dY, K), expected, atol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_gauss_newton_metric_and_spd_solve(seed):
    Ms, p, y, _ = _views(seed)
    S = sum(interaction(M, y[s]).T @ interaction(M, y[s]) / depth(M, p) for s, M in Ms.items())
    S = S + 1e-3 * np.trace(S) / 3 * np.eye(3)
    np.testing.assert_allclose(laws.gauss_newton_metric(Ms, y, p), np.linalg.inv(S), rtol=1e-10)
    w = np.random.default_rng(seed).normal(size=3)
    np.testing.assert_allclose(laws.solve_spd(S, w), np.linalg.solve(S, w), rtol=1e-10)
    with pytest.raises(np.linalg.LinAlgError, match="positive definite"):
        laws.solve_spd(-S, w)


def test_tick_reproduces_the_recorded_commands():
    """The UR3e loop's commands equal the recorded ones (recorded before the tick was
    restructured; again when the stereo-consistent target became the least-pixel-error
    point)."""
    ref = np.load(ROOT / "benchmarks" / "data" / "ur3e_loop_qd_reference.npy")
    rec = ur3e_loop.record(ROOT / "sim" / "assets" / "ur3e.urdf", 300)
    qd = np.array([r.qd for r in rec.records])
    np.testing.assert_allclose(qd, ref[:300], rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_joint_velocity_holds_orientation_and_matches_the_stacked_form(seed):
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(6, 6))
    p_dot = rng.normal(size=3)
    qd = laws.joint_velocity(p_dot, J[:3], J[3:], damping=0.0)
    np.testing.assert_allclose(J @ qd, np.r_[p_dot, 0, 0, 0], atol=1e-9)  # exact for full rank
    np.testing.assert_array_equal(laws.held_joint_velocity(p_dot, J, damping=0.0), qd)
    # without the orientation: the minimum-norm solution (pseudo-inverse)
    qd3 = laws.joint_velocity(p_dot, J[:3], damping=0.0)
    np.testing.assert_allclose(qd3, np.linalg.pinv(J[:3]) @ p_dot, atol=1e-10)
