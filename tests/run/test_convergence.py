"""Time-series figures: overshoot, straightness of a path, settle time."""

import numpy as np
import pytest

from qpservo.run.convergence import line_deviation, overshoot, settle_time


def test_overshoot_of_decays_and_crossings():
    t = np.linspace(0, 5, 200)
    assert overshoot(0.01 * np.exp(-t), 5e-4) == 0.0
    e = -0.01 * np.exp(-t) * np.cos(3 * t)  # starts negative, crosses zero
    assert overshoot(e, 5e-4) == pytest.approx(np.max(e) / 0.01)
    assert overshoot(e, 5e-4) > 0.1
    # a feature starting at its goal: its wobble is measured against the floor
    assert overshoot(np.array([1e-5, -2e-5, 0.0]), 5e-4) == pytest.approx(2e-5 / 5e-4)


def test_line_deviation_and_settle_time():
    s = np.linspace(0, 1, 50)
    line = np.c_[10 + 30 * s, 5 - 20 * s]
    assert line_deviation(line) == pytest.approx(0.0, abs=1e-12)
    bent = line + np.c_[np.zeros(50), 3 * np.sin(np.pi * s)]
    d = 3 * 30 / np.hypot(30, 20)  # the bump measured perpendicular to the chord
    assert line_deviation(bent) == pytest.approx(d, rel=1e-2)
    t = np.arange(6) * 0.5
    assert settle_time(np.array([0, 1, 0, 1, 1, 1], bool), t) == 1.5
    assert settle_time(np.array([1, 1, 0], bool), t[:3]) is None
