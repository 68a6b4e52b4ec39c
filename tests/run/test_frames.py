"""Stale frames are detected and never learned from; a lost view stops the arm and the
episode resumes when the view is back (real episodes through the fault-injecting world)."""

import numpy as np
import pytest

from qpservo.control import Goal, StereoServo
from qpservo.model.camera import project
from qpservo.model.point_mass import PointMassModel
from qpservo.run.frames import FrameGate
from qpservo.run.measurement import EpisodeAbort, PegMeasurement
from qpservo.testing.kinsim import make_scene

SIDES = ("left", "right")


def img(k: int) -> np.ndarray:
    return np.full((4, 5, 3), k, np.uint8)


def test_a_repeated_frame_is_stale_only_when_the_arm_moved():
    gate = FrameGate(moved_m=5e-4, history=3)
    p0, p1 = np.zeros(3), np.array([0.001, 0, 0])
    assert gate.stale({"left": img(1)}, p0) == {"left": False}
    assert gate.stale({"left": img(1)}, p0) == {"left": False}  # still scene: same frame is fine
    assert gate.stale({"left": img(1)}, p1) == {"left": True}  # moved: a repeat is stale
    assert gate.stale({"left": img(2)}, p1) == {"left": False}
    assert gate.stale({"left": img(1)}, p1) == {"left": True}  # an older frame, late
    for k in (3, 4, 5):
        gate.stale({"left": img(k)}, p1)
    assert gate.stale({"left": img(1)}, p1) == {"left": False}  # forgotten (history 3)
    assert gate.stale_frames == 2


class ScriptedTracker:
    def __init__(self, script):
        self.script, self.calls = list(script), 0

    def update(self, images):
        self.calls += 1
        return self.script.pop(0)


def measurement(script, **kw):
    first = {s: np.array([100.0, 100.0]) for s in SIDES}
    kw.setdefault("max_lost_frames", 5)
    return PegMeasurement(
        ScriptedTracker(script), first, first, occlusion_guard_px=8.0, max_stale_frames=2, **kw
    )


def test_stale_frames_are_not_tracked_and_not_fresh_and_go_blind_when_long():
    pt = {s: np.array([110.0, 90.0]) for s in SIDES}
    m = measurement([pt, pt])
    frame = {s: img(7) for s in SIDES}
    for k in range(4):
        m.measure(frame, np.array([0.001 * k, 0, 0]), "approach", {})
        if k == 0:
            assert m.fresh == {"left": True, "right": True} and m.blind == ()
    assert m.tracker.calls == 1  # the repeats never reached the tracker
    assert m.fresh == {"left": False, "right": False}
    assert m.blind == ("left", "right")  # 3 stale frames > max_stale_frames
    np.testing.assert_array_equal(m.last["left"], [110.0, 90.0])  # held


def test_a_lost_view_is_blind_held_and_aborts_after_the_bound():
    pt = {"left": np.array([110.0, 90.0]), "right": None}
    m = measurement([pt] * 7, max_lost_frames=5)
    for k in range(5):
        m.measure({s: img(k) for s in SIDES}, np.zeros(3), "approach", {})
        assert m.blind == ("right",) and m.fresh == {"left": True, "right": False}
    with pytest.raises(EpisodeAbort, match="right view: 6 frames without the peg point"):
        m.measure({s: img(9) for s in SIDES}, np.zeros(3), "approach", {})


def test_dead_reckoned_points_are_the_estimate_s_prediction_and_not_fresh():
    M = np.hstack([np.eye(3) * [500.0, 500.0, 1.0], [[320.0], [240.0], [1.0]]])
    pt = {s: np.array([110.0, 95.0]) for s in SIDES}  # 5 px above the hole point: occluded
    Ms = {s: M for s in SIDES}
    m = measurement([pt])
    m.measure({s: img(1) for s in SIDES}, np.zeros(3), "alignment", {})
    assert m.fresh == {"left": True, "right": True}
    m.measure({s: img(2) for s in SIDES}, np.zeros(3), "insertion", Ms)  # anchored here
    y = m.measure({s: img(3) for s in SIDES}, np.array([0.01, 0, 0]), "insertion", Ms)
    assert m.dead_reckoning and m.tracker.calls == 1  # the tracker is no longer asked
    assert m.fresh == {"left": False, "right": False}
    np.testing.assert_allclose(y["left"], [110.0 + 500 * 0.01, 95.0])  # moved with the model


def test_the_servo_does_not_learn_from_a_view_marked_not_fresh():
    sc = make_scene(3)
    servo = StereoServo(PointMassModel(), sc.nominal["left"].M, sc.nominal["right"].M)
    Mt = {s: sc.cams[s].M for s in SIDES}
    yh = {s: project(Mt[s], sc.hole) for s in SIDES}
    p = sc.p0.copy()
    for k in range(5):
        y = {s: project(Mt[s], p) for s in SIDES}
        qd, _ = servo.tick(p, y, yh, Goal(yh), 1 / 30, learn={"left": True, "right": k == 0})
        p = p + np.array([0.01, -0.005, 0.004])  # 1.2 cm between samples
    assert servo.estimators["left"].samples == 5
    assert servo.estimators["right"].samples == 1


# ---------------------------------------------------------------- real episodes (320x240)
def _episode(faults):
    from qpservo.run.runner import EpisodeOptions, run_episode
    from qpservo.task.spec import Task
    from qpservo.testing.faults import FaultyWorld

    t = Task.from_yaml("tasks/cylinder.yaml")
    task = t.model_copy(update={"params": {k: v / 2 for k, v in t.params.items()}})
    opts = EpisodeOptions(image_size=(320, 240), progress=False, video=False, plots=False)
    held = {}

    def wrap(world):
        held["w"] = FaultyWorld(world, faults)
        return held["w"]

    report = run_episode(task, out_dir=None, options=opts, wrap=wrap)
    return report, held["w"]


def test_a_blackout_stops_the_arm_and_the_episode_resumes_to_success():
    from qpservo.testing.faults import At, Blackout

    report, world = _episode([Blackout(At("approach", 1.0), 15)])
    assert report["status"] == "ok" and report["success"] is True, report["stop_reason"]
    (hold,) = report["blind_holds"]
    assert hold["end_s"] - hold["start_s"] == pytest.approx(0.5, abs=0.04)  # 15 frames
    speeds = np.array(world.peg_speeds)
    during = speeds[(speeds[:, 0] > hold["start_s"] + 0.2) & (speeds[:, 0] <= hold["end_s"])]
    assert during.size and during[:, 1].max() < 2e-3  # stopped while blind [m/s]
    after = speeds[(speeds[:, 0] > hold["end_s"]) & (speeds[:, 0] < hold["end_s"] + 0.5)]
    assert after[:, 1].max() > 0.01  # moving again
    assert report["lost_frames"] == 30  # 15 frames x 2 views, none learned from


def test_a_blackout_longer_than_the_bound_aborts_with_the_arm_already_stopped():
    from qpservo.testing.faults import At, Blackout

    report, world = _episode([Blackout(At("approach", 1.0), 60, views=("left",))])
    assert report["status"] == "failed" and "left view" in report["stop_reason"]
    assert report["stop"]["joint_speed_rad_s"] < 1e-2  # at rest when the abort came
    assert report["stop"]["still_after_s"] is not None
