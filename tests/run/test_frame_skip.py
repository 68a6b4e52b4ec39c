"""Renders a run can skip, and the frame hook through the release phase (the real loop)."""

from dataclasses import replace

import numpy as np
import pytest

from qpservo.run.report import REPRODUCIBLE_FIELDS
from qpservo.run.runner import EpisodeOptions, run_episode
from qpservo.testing.tasks import small_task

SMALL = EpisodeOptions(image_size=(320, 240), progress=False, video=False, plots=False, seed=0)


@pytest.fixture(scope="module")
def runs():
    """The same episode without a frame consumer and with one (every tick rendered)."""
    plain = run_episode(small_task(), out_dir=None, options=SMALL)
    frames: list[tuple[float, str, np.ndarray]] = []

    def on_frame(t, images, y_peg, y_hole, goal) -> None:
        frames.append((t, goal.name, images["left"].copy()))

    hooked = run_episode(small_task(), out_dir=None, options=SMALL, on_frame=on_frame)
    return plain, hooked, frames


def test_skipped_renders_change_nothing_the_episode_measures(runs):
    plain, hooked, _ = runs
    assert plain["status"] == hooked["status"] == "ok", plain["stop_reason"]
    # the peg point is dead-reckoned inside the hole: those ticks' images are not rendered
    assert plain["frames_skipped"] > 10 and hooked["frames_skipped"] == 0
    for key in REPRODUCIBLE_FIELDS:
        assert plain[key] == hooked[key], key
    assert plain["phases"] == hooked["phases"]


def test_the_frame_hook_sees_the_release_phase(runs):
    _, hooked, frames = runs
    release = next(p for p in hooked["phases"] if p["kind"] == "release")
    seen = [(t, img) for t, name, img in frames if name == release["name"]]
    period = 1 / 30
    assert len(seen) >= round(0.5 / period) - 1  # LoopLimits.release_wait_s of frames
    assert seen[-1][0] >= release["end_s"] - 1.5 * period
    # real frames of the release: the gripper opens, the images change
    assert not np.array_equal(seen[0][1], seen[-1][1])
    times = [t for t, _, _ in frames]
    assert np.all(np.diff(times) > 0)


def test_a_wrapped_world_is_rendered_every_tick():
    """Injected faults count frames: a wrapped world sees the frame stream as it was."""
    captures = []

    class Counting:
        def __init__(self, world):
            self._w = world

        def __getattr__(self, name):
            return getattr(self._w, name)

        def capture(self):
            captures.append(self._w.now())
            return self._w.capture()

    opts = replace(SMALL, max_time_s=60.0)
    rep = run_episode(small_task(), out_dir=None, options=opts, wrap=Counting)
    assert rep["status"] == "ok" and rep["frames_skipped"] == 0
    insertion = next(p for p in rep["phases"] if p["kind"] == "insertion")
    assert sum(insertion["start_s"] < t < insertion["end_s"] for t in captures) > 10


def _with_regions(task, on: bool):
    return task.model_copy(
        update={"perception": task.perception.model_copy(update={"read_regions": on})}
    )


@pytest.mark.slow
def test_reading_only_the_tracker_s_regions_keeps_the_episode():
    """At 640x480 the loop reads out only the tracker's regions (the simulator renders only
    them); the episode is the whole-frame one up to the renderer's rounding inside the
    regions (a few pixels one grey level apart), so it succeeds alike, close by."""
    from qpservo.task.spec import Task

    task = Task.from_yaml("tasks/square.yaml")
    opts = replace(SMALL, image_size=None, trial=2, seed=3)
    part = run_episode(_with_regions(task, True), out_dir=None, options=opts)
    whole = run_episode(_with_regions(task, False), out_dir=None, options=opts)
    assert part["success"] and whole["success"], (part["stop_reason"], whole["stop_reason"])
    assert whole["region_views"] == 0 and whole["region_fraction_mean"] == 1.0
    assert part["region_views"] > 0.5 * 2 * (part["ticks"] - part["frames_skipped"])
    assert part["region_fraction_mean"] < 0.6
    assert abs(part["align_error_mm"] - whole["align_error_mm"]) < 0.3
    for side in ("left", "right"):
        assert part["true_sse_px"][side] < 0.5 and whole["true_sse_px"][side] < 0.5
