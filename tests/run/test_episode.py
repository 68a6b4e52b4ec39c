"""Reduced end to end: one pair, one repetition, small images, the real world and loop."""

import json

import pytest

from qpservo.run.report import REPRODUCIBLE_FIELDS
from qpservo.run.runner import EpisodeOptions, run_episode_file
from qpservo.testing.tasks import small_task

SMALL = EpisodeOptions(image_size=(320, 240), progress=False, video=True, seed=0)


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    out = tmp_path_factory.mktemp("episode")
    report = run_episode_file(small_task(), out_dir=out, options=SMALL)
    return out, report


def test_adaptive_episode_succeeds(episode):
    out, report = episode
    assert report["status"] == "ok", report["stop_reason"]
    assert report["success"] is True, report.get("success_detail")
    assert [p["name"] for p in report["phases"]] == [
        "approach",
        "alignment",
        "insertion",
        "release",
    ]
    assert report["insertion_depth_mm"] >= 30.0
    assert report["collisions_before_insertion"] == 0
    for key in ("sse_px", "true_sse_px"):
        assert set(report[key]) == {"left", "right"}
        assert all(0.0 <= v < 2.0 for v in report[key].values()), report[key]
    assert 0.0 <= report["align_error_mm"] < 2.5  # the radial clearance
    assert report["max_constraint_violation_px"] <= 0.5
    assert report["tick_ms"]["median"] > 0 and report["qp_ms"]["p99"] >= report["qp_ms"]["median"]
    assert report["render_ms"] > 0 and report["sim_time_s"] > 5 and report["wall_time_s"] > 0
    assert report["selector"]["backend"] == "geometric"
    assert set(report["selector"]["relations"]) == {"approach", "alignment"}
    # a single tracked point does not excite every direction of M (docs/controller.md):
    # the image converges, the estimate need not; both errors are reported
    for key in ("estimate_error", "estimate_error_initial"):
        assert set(report[key]) == {"left", "right"} and all(e >= 0 for e in report[key].values())
    assert report["seed"] == 0 and report["version"]
    on_disk = json.loads((out / "report.json").read_text())
    assert on_disk["success"] is True and on_disk["status"] == "ok"
    for name in ("error.png", "snapshots.png", "episode.gif"):
        assert (out / name).stat().st_size > 1000


def test_interrupted_run_leaves_its_report(tmp_path, monkeypatch):
    import qpservo.run.runner as runner

    calls = []

    def interrupting_printer():
        def show(line: str) -> None:
            calls.append(line)
            if len(calls) == 3:
                raise KeyboardInterrupt

        return show

    monkeypatch.setattr(runner, "_progress_printer", interrupting_printer)
    opts = EpisodeOptions(image_size=(320, 240), progress=True, video=False)
    with pytest.raises(KeyboardInterrupt):
        run_episode_file(small_task(), out_dir=tmp_path, options=opts)
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["status"] == "interrupted"
    assert "Ctrl-C" in report["stop_reason"]
    assert report["phases"][0]["name"] == "approach" and report["sim_time_s"] > 0
    assert report["tick_ms"]["median"] > 0
    assert report["stop"]["still_after_s"] is not None  # the arm was stopped first
    assert (tmp_path / "error.png").exists()  # pictures of what ran


def test_recorded_transcript_replays_to_the_same_numbers(tmp_path):
    from dataclasses import replace

    rec = run_episode_file(
        small_task(), out_dir=tmp_path / "rec", options=replace(SMALL, video=False, record=True)
    )
    transcript = tmp_path / "rec" / "transcript.json"
    assert transcript.exists() and rec["selector"]["backend"] == "geometric"
    rep = run_episode_file(
        small_task(),
        out_dir=tmp_path / "rep",
        options=replace(SMALL, video=False, selector="replay", transcript=str(transcript)),
    )
    assert rep["selector"]["backend"] == "replay" and not rep["selector"]["notes"]
    for key in REPRODUCIBLE_FIELDS:
        assert rep[key] == rec[key], key
    assert [p["end_s"] for p in rep["phases"]] == [p["end_s"] for p in rec["phases"]]
