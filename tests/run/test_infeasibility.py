"""Infeasibility is explicit: counted per phase, a persistent one stops with the rows named
(and the peg kept in view), a shrinking one (entering a region) does not."""

from types import SimpleNamespace

import numpy as np
import pytest

from qpservo.run.infeasibility import InfeasibilityMonitor


def rec(status, slack=None):
    result = SimpleNamespace(violated=("fov/left/u_min",))
    return SimpleNamespace(status=status, slack_px=slack or {}, result=result, solver_status="x")


def test_a_shrinking_slack_is_a_recovery_not_a_stop():
    mon = InfeasibilityMonitor(persist_s=0.5)
    for k in range(30):  # 1 s of infeasible ticks, the slack shrinking 10 % a tick
        t = k / 30
        assert mon.on_tick(t, "approach", rec("infeasible", {"relation[5]": 50 * 0.9**k})) is None
    assert mon.on_tick(1.0, "approach", rec("optimal")) is None
    assert mon.fields() == {"infeasible_ticks_by_phase": {"approach": 30}}


def test_a_persistent_infeasibility_stops_naming_the_rows():
    mon = InfeasibilityMonitor(persist_s=0.5)
    reasons = [
        mon.on_tick(k / 30, "alignment", rec("infeasible", {"relation[1]": 40.0, "relation[0]": 3}))
        for k in range(20)
    ]
    first = next(i for i, r in enumerate(reasons) if r)
    assert first == 15  # 0.5 s
    assert "relation[0] (3.0 px), relation[1] (40.0 px)" in reasons[first]
    assert "'alignment'" in reasons[first]


def test_least_violating_only_counts_and_a_hard_conflict_stops_at_once():
    mon = InfeasibilityMonitor(policy="least_violating", persist_s=0.1)
    for k in range(30):
        assert mon.on_tick(k / 30, "approach", rec("infeasible", {"relation[0]": 9.0})) is None
    reason = mon.on_tick(1.0, "approach", rec("failed"))
    assert "hard rows conflict" in reason and "fov/left/u_min" in reason
    with pytest.raises(ValueError, match="policy"):
        InfeasibilityMonitor(policy="ignore")


def test_an_unsatisfiable_relation_stops_the_real_loop_with_the_rows_named():
    from qpservo.run.runner import EpisodeOptions, run_episode
    from qpservo.task.spec import Task
    from qpservo.testing.faults import FaultyWorld

    t = Task.from_yaml("tasks/cylinder.yaml")
    phases = [
        p.model_copy(update={"relation": "v_peg < v_hole - 5000"}) if p.name == "approach" else p
        for p in t.phases
    ]
    task = t.model_copy(update={"phases": phases})
    held = {}

    def wrap(world):
        held["w"] = FaultyWorld(world, [])
        return held["w"]

    opts = EpisodeOptions(image_size=(320, 240), progress=False, video=False, plots=False)
    report = run_episode(task, out_dir=None, options=opts, wrap=wrap)
    assert report["status"] == "failed"
    assert "infeasible relations in phase 'approach'" in report["stop_reason"]
    assert "relation[" in report["stop_reason"]
    assert report["infeasible_ticks_by_phase"]["approach"] >= 15
    assert report["stop"]["still_after_s"] is not None
    truth = held["w"].truth()
    for side in ("left", "right"):  # the peg never left the images
        u, v = truth.peg_px[side]
        assert 0 < u < 320 and 0 < v < 240
    assert held["w"].max_peg_speed_m_s <= 0.11
    assert np.isfinite(report["sim_time_s"]) and report["sim_time_s"] < 2.0
