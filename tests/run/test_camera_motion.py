"""The hole is measured, not remembered: a bumped camera is detected from the hole point,
the loop adopts the new point, the estimate is translated and re-opened, the report names
the camera (a camera really panned in the simulated world)."""

import numpy as np
import pytest

from qpservo.model.camera import project
from qpservo.model.estimator import ProjectionEstimator
from qpservo.run.hole import HoleMonitor
from qpservo.testing.kinsim import make_scene


def test_noise_is_ignored_and_a_confirmed_shift_moves_the_hole_point():
    y = {"left": np.array([100.0, 80.0]), "right": np.array([120.0, 80.0])}
    mon = HoleMonitor(y, moved_px=2.0, confirm_frames=3)
    rng = np.random.default_rng(0)
    for k in range(50):  # 0.3 px noise: nothing happens
        meas = {s: y[s] + rng.normal(scale=0.3, size=2) for s in y}
        assert mon.update(k / 30, "approach", meas) == []
    np.testing.assert_array_equal(y["left"], [100.0, 80.0])
    bumped = np.array([105.0, 80.5])
    assert mon.update(2.0, "approach", {"left": bumped}) == []
    assert mon.update(2.03, "approach", {"left": bumped}) == []
    (ev,) = mon.update(2.07, "alignment", {"left": bumped, "right": y["right"]})
    assert ev.view == "left" and ev.phase == "alignment" and ev.time_s == 2.07
    assert ev.magnitude_px == pytest.approx(np.hypot(5.0, 0.5))
    np.testing.assert_allclose(y["left"], bumped)  # the loop's point, updated in place
    assert mon.update(2.1, "alignment", {"left": bumped}) == []  # the new normal
    assert "left camera moved (5.0 px" in mon.summary()


def test_shift_image_translates_every_projection_and_reopens_the_estimate():
    sc = make_scene(1)
    est = ProjectionEstimator(sc.nominal["left"].M)
    rng = np.random.default_rng(1)
    pts = sc.hole + rng.normal(scale=0.05, size=(5, 3))
    before = [project(est.M, p) for p in pts]
    est.shift_image(np.array([4.0, -1.5]))
    for p, y0 in zip(pts, before, strict=True):
        np.testing.assert_allclose(project(est.M, p), y0 + [4.0, -1.5], atol=1e-9)
    assert np.linalg.norm(est.M[2, :3]) == pytest.approx(1.0)


def test_a_camera_panned_1_deg_in_approach_is_detected_and_the_episode_succeeds():
    from qpservo.run.runner import EpisodeOptions, run_episode
    from qpservo.task.spec import Task
    from qpservo.testing.faults import At, CameraBump, FaultyWorld

    t = Task.from_yaml("tasks/cylinder.yaml")
    task = t.model_copy(update={"params": {k: v / 2 for k, v in t.params.items()}})
    held = {}

    def wrap(world):
        held["w"] = FaultyWorld(world, [CameraBump(At("approach", 1.0), "left", pan_deg=1.0)])
        return held["w"]

    opts = EpisodeOptions(image_size=(320, 240), progress=False, video=False, plots=False)
    report = run_episode(task, out_dir=None, options=opts, wrap=wrap)
    assert report["status"] == "ok" and report["success"] is True, report["stop_reason"]
    (moved,) = report["camera_moved"]
    bump_t = held["w"].faults[0].applied_at_s
    assert moved["view"] == "left" and 0 < moved["time_s"] - bump_t <= 0.15  # 3 frames
    # 1 deg at f = 120 / tan(fovy / 2) px: the hole's true image shift, from the world
    assert 3.5 < moved["magnitude_px"] < 6.0
    assert report["true_sse_px"]["left"] < 2.0  # converged on the moved camera's image
    assert report["collisions_before_insertion"] == 0


def test_the_simulated_camera_really_moves():
    from sim.world import open_world

    w = open_world("tasks/cylinder.yaml", trial=1, randomize=False, image_size=(320, 240))
    try:
        hole = w.truth().hole_point
        before = w.project("left", hole)
        img0 = w.render("left")
        w.move_camera("left", pan_deg=1.0)
        after = w.project("left", hole)
        f = 120 / np.tan(np.radians(w.model.cam_fovy[w.cameras.camera_id("left")]) / 2)
        # a pan about the vertical seen by a camera looking down at 35 deg: f tan(1) cos(35)
        el = np.radians(w.task.scene.camera_elevation_deg)
        expected = f * np.tan(np.radians(1.0)) * np.cos(el)
        assert np.hypot(*(after - before)) == pytest.approx(expected, rel=0.03)
        assert not np.array_equal(img0, w.render("left"))
        np.testing.assert_allclose(w.project("right", hole), w.project("right", hole))
    finally:
        w.close()


def test_a_step_in_one_view_is_a_camera_motion_an_outlier_or_a_common_jump_is_not():
    from qpservo.run.hole import PegStepDetector

    z = np.zeros(2)
    step = np.array([9.8, -0.2])
    det = PegStepDetector(jump_px=4.0, quiet_px=1.5, confirm_frames=3)
    assert det.update(1.0, "alignment", {"left": step, "right": z + 0.3}) == []
    assert det.update(1.03, "alignment", {"left": z + 0.2, "right": z}) == []
    assert det.update(1.07, "alignment", {"left": z, "right": z}) == []
    (ev,) = det.update(1.1, "alignment", {"left": z, "right": z})
    assert ev.view == "left" and ev.time_s == 1.0 and ev.shift_px == (9.8, -0.2)
    # a one-frame outlier snaps back: the residual the frame after is -step
    assert det.update(2.0, "alignment", {"left": step, "right": z}) == []
    assert det.update(2.03, "alignment", {"left": -step, "right": z}) == []
    assert all(det.update(2.1 + k, "alignment", {"left": z, "right": z}) == [] for k in range(4))
    # both views jump: the robot moved (or was hit), not one camera
    assert det.update(3.0, "alignment", {"left": step, "right": step}) == []
    assert all(det.update(3.1 + k, "alignment", {"left": z, "right": z}) == [] for k in range(4))
    # where the hole is measured, the hole monitor decides
    assert det.update(4.0, "alignment", {"left": step, "right": z}, {"left"}) == []
    assert all(det.update(4.1 + k, "alignment", {"left": z, "right": z}) == [] for k in range(4))


def test_a_large_step_is_confirmed_while_the_servo_reacts_to_it():
    from qpservo.run.hole import PegStepDetector

    z = np.zeros(2)
    big = np.array([29.3, -0.2])  # 3 deg of pan at 640x480
    det = PegStepDetector()
    det.update(3.1, "alignment", {"left": big, "right": z})
    react = np.array([3.5, -1.0])  # the prediction follows the servo's reaction roughly
    assert det.update(3.13, "alignment", {"left": react, "right": z + 0.8}) == []
    assert det.update(3.17, "alignment", {"left": react, "right": z}) == []
    (ev,) = det.update(3.2, "alignment", {"left": react, "right": z})
    assert ev.magnitude_px == pytest.approx(29.3, abs=0.01)
    det.update(4.0, "alignment", {"left": big, "right": z})
    assert det.update(4.03, "alignment", {"left": -big, "right": z}) == []  # snapped back
    assert all(det.update(4.1 + k, "alignment", {"left": z, "right": z}) == [] for k in range(4))
