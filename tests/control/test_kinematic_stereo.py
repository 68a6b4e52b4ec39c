"""Kinematic stereo simulation: adaptive law from a 30 % / 15 deg / 10 cm wrong guess
converges to < 0.3 px in both views without violating the approach relation by > 0.5 px
(10 seeds here; 100 in benchmarks/servo_bench.py)."""

import numpy as np
import pytest

from qpservo.settings.controller import ControllerSettings
from qpservo.testing import kinsim

SEEDS = range(10)


@pytest.fixture(scope="module")
def adaptive():
    return [kinsim.run(s, ControllerSettings()) for s in SEEDS]


def test_adaptive_converges_in_both_views(adaptive):
    for r in adaptive:
        assert max(r.final_err_px.values()) < 0.3, r.final_err_px
        assert max(r.approach_err_px.values()) < 0.3, r.approach_err_px
        assert r.max_violation_px <= 0.5
        assert r.statuses.get("optimal", 0) == sum(r.statuses.values())


def test_estimates_move_toward_truth(adaptive):
    before = np.array([list(r.M0_rel_err.values()) for r in adaptive])
    after = np.array([list(r.M_rel_err.values()) for r in adaptive])
    # a single point only excites M along its (nearly planar) trajectory: the estimate
    # improves on average but does not converge fully (reported in the benchmark)
    assert after.mean() < 0.8 * before.mean()


def test_calibrated_baseline_converges():
    for s in range(3):
        r = kinsim.run(s, ControllerSettings(), calibrated=True)
        assert max(r.final_err_px.values()) < 0.3
        assert r.max_violation_px <= 0.5
