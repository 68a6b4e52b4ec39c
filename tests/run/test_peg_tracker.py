"""The episode's tracker on rendered frames: the peg as StereoTracker tracks it, the static
hole measured on a schedule, and at once (every frame) when a view moves."""

import numpy as np
import pytest

from qpservo.perception.tracking import StereoTracker
from qpservo.run.peg_tracker import EpisodeTracker
from qpservo.selectors import GeometricSelector
from qpservo.testing.tasks import small_task


@pytest.fixture(scope="module")
def stream():
    """The first frame, its selection, and 8 frames of the arm moving (320x240)."""
    from sim.world import open_world

    task = small_task()
    w = open_world(task, seed=4, trial=1, image_size=(320, 240))
    try:
        first = dict(zip(("left", "right"), w.capture(), strict=True))
        sel = GeometricSelector().select(task, first, seed=0)
        frames = []
        for _ in range(8):
            w.command_joint_velocity(np.array([0.05, -0.04, 0.03, 0.0, 0.0, 0.0]))
            w.tick()
            frames.append(dict(zip(("left", "right"), w.capture(), strict=True)))
    finally:
        w.close()
    return task, sel, first, frames


def test_the_peg_is_tracked_as_by_the_stereo_tracker_the_hole_every_third_frame(stream):
    task, sel, first, frames = stream
    ours, plain = EpisodeTracker(task, sel, first), StereoTracker(task, sel, first)
    for images in frames:
        peg = ours.update(images)
        ref = plain.update(images)
        for v in ("left", "right"):
            assert peg[v] is not None
            np.testing.assert_array_equal(peg[v], ref[v]["peg"].uv)
            # in view every frame: measured again or carried, close to the new measurement
            assert set(ours.hole) == {"left", "right"}
            assert np.hypot(*(ours.hole[v] - ref[v]["hole"].uv)) < 0.5
    # 8 frames x 2 views: the first frame, then every third (the hole did not move)
    assert 4 <= ours.hole_measurements <= 8


def test_a_moved_view_is_measured_at_once_and_on_every_frame_until_adopted(stream):
    task, sel, first, frames = stream
    tr = EpisodeTracker(task, sel, first)
    still = frames[0]
    tr.update(still)
    hole0 = tr.hole["left"].copy()
    shifted = {"left": np.roll(still["left"], 6, axis=1), "right": still["right"]}
    counts = []
    for _ in range(4):
        n = tr.hole_measurements
        tr.update(shifted)
        counts.append(tr.hole_measurements - n)
        assert tr.hole["left"][0] == pytest.approx(hole0[0] + 6, abs=0.5)
    assert all(c >= 1 for c in counts)  # the left view each frame, the right on schedule
    tr.camera_moved("left", np.array([6.0, 0.0]))  # the loop adopted the motion
    n = tr.hole_measurements
    for _ in range(3):
        tr.update(shifted)
    assert tr.hole_measurements - n <= 2  # back on the schedule (both views)


def test_bad_schedule_is_refused(stream):
    task, sel, first, _ = stream
    with pytest.raises(ValueError, match="hole_every"):
        EpisodeTracker(task, sel, first, hole_every=0)
