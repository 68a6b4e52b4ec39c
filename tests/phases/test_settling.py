"""The settling rule: an alignment phase ends when its error has stopped changing."""

import numpy as np
import pytest

from qpservo.phases import PhaseMachine, PhaseSpec, Settling, error_rate_px_s, settling_of
from qpservo.settings.controller import ControllerSettings
from qpservo.task.spec import Phase

relations = pytest.importorskip("relations")

HOLE = {"left": np.array([300.0, 350.0]), "right": np.array([340.0, 345.0])}
TARGET = {"left": np.array([300.0, 320.0]), "right": np.array([340.0, 315.0])}
S = ControllerSettings(consistent_targets=False)
DT = 1 / 30  # the control period [s]


def _machine(settling):
    c = relations.compile("u_peg = u_hole and v_peg = v_hole - 30", {})
    spec = PhaseSpec.from_compiled(
        "alignment", "alignment", c, tolerance_px=1.0, dwell_s=0.3, timeout_s=20, settling=settling
    )
    return PhaseMachine([spec], S)


def _run(machine, error_of_t, t_max=10.0):
    """Feed the peg at ``error_of_t(t)`` px right of its target in both views; return
    (end time [s], reason) of the phase (None if it did not end)."""
    for k in range(int(t_max / DT)):
        t = k * DT
        e = error_of_t(t)
        machine.step(t, np.zeros(3), {s: TARGET[s] + [e, 0.0] for s in TARGET}, HOLE)
        if machine.completions:
            return machine.completions[0][1], machine.completions[0][2]
    return None, None


def test_error_rate_is_the_least_squares_slope():
    t = np.linspace(0, 0.6, 19)
    assert error_rate_px_s(list(zip(t, 0.7 - 2.0 * t, strict=True))) == pytest.approx(-2.0)
    rng = np.random.default_rng(0)
    noisy = 0.5 + 0.3 * t + rng.normal(0, 0.01, t.size)
    assert error_rate_px_s(list(zip(t, noisy, strict=True))) == pytest.approx(0.3, abs=0.05)
    assert np.isnan(error_rate_px_s([(0.0, 1.0), (0.1, 1.0)]))
    assert np.isnan(error_rate_px_s([(0.2, 1.0)] * 4))


def test_an_exponential_decay_ends_once_settled_not_at_the_tolerance():
    def decay(t):
        return 3.0 * np.exp(-2.0 * t)  # the law's decay at gain 2 /s

    t_tol, why_tol = _run(_machine(None), decay)
    t_set, why_set = _run(_machine(Settling(rate_px_s=0.3, window_s=0.6)), decay)
    assert "median error" in why_tol and decay(t_tol) < 1.0
    assert why_set.startswith("settled")
    # the rate 2 e is below 0.3 px/s over the window: e ~ 0.15 px, not the 1 px tolerance
    assert decay(t_set) < 0.2 < decay(t_tol)
    assert t_set - t_tol == pytest.approx(np.log(1.0 / 0.15) / 2.0, abs=0.5)


def test_a_drifting_error_ends_on_the_settle_timeout_and_says_so():
    def drift(t):
        return 0.05 + 0.4 * t  # inside the 1 px tolerance, but drifting at 0.4 px/s

    t_end, why = _run(_machine(Settling(rate_px_s=0.3, window_s=0.6, timeout_s=1.5)), drift)
    assert why is not None and why.startswith("settle timeout"), why
    assert "not settled 1.5 s" in why and "+0.40 px/s" in why
    assert t_end == pytest.approx(1.5, abs=2 * DT)


def test_a_constant_offset_inside_the_tolerance_is_settled_at_once():
    t_end, why = _run(_machine(Settling(rate_px_s=0.3)), lambda t: 0.6)
    assert why.startswith("settled") and "0.60 px" in why
    assert t_end < 0.7  # dwell (0.3 s) and the rate window (0.6 s)


def test_task_phases_get_the_alignment_default_and_can_switch_it_off():
    align = Phase(name="alignment", from_selector=True, template="u_peg = u_hole")
    assert settling_of(align) == Settling(rate_px_s=0.3, window_s=0.6, timeout_s=3.0)
    approach = Phase(name="approach", from_selector=True, template="v_peg < v_hole - 10")
    assert settling_of(approach) is None
    off = Phase(name="alignment", from_selector=True, template="u_peg = u_hole", settle_rate_px_s=0)
    assert settling_of(off) is None
    with pytest.raises(ValueError, match="window_s"):
        Settling(rate_px_s=0.3, window_s=0.0)
