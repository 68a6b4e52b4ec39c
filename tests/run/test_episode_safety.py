"""Every exit of the real loop stops the arm first and leaves a complete report: an abort,
a crash, SIGTERM to a real ``qpservo run`` (exit 143), and SIGKILL (the last flushed report
is valid and shows the phases reached). Small images, short runs."""

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import qpservo.run.runner as runner
from qpservo.control.servo import StereoServo
from qpservo.run.report import ReportWriter
from qpservo.run.runner import EpisodeOptions
from qpservo.testing.tasks import small_task

OPTS = EpisodeOptions(image_size=(320, 240), progress=False, video=False, plots=False, seed=0)
ROOT = Path(__file__).resolve().parents[2]


def run_in_world(out, opts=OPTS):
    """Run one episode in a world the test keeps (to look at the arm afterwards)."""
    task = runner._task_for(small_task(), opts)
    world = runner.open_world("sim", task, seed=0, trial=1, image_size=opts.image_size)
    try:
        report = runner._run_in(world, task, ReportWriter(out), out, opts)
    except BaseException as exc:  # the test looks at the report on disk
        report = exc
    return world, report


def assert_stopped(world, report):
    stop = report["stop"]
    assert stop["still_after_s"] is not None and stop["still_after_s"] <= 0.5, stop
    assert np.abs(world.joint_velocities()).max() < 2e-3
    for key in ("status", "stop_reason", "collisions_before_insertion", "peak_contact_force_N"):
        assert report[key] is not None, key


def test_an_abort_stops_the_arm_first(tmp_path):
    world, report = run_in_world(tmp_path, replace(OPTS, max_time_s=1.0))
    try:
        assert report["status"] == "failed" and "time limit" in report["stop_reason"]
        assert report["stop"]["joint_speed_rad_s"] > 0.01  # it was moving
        assert_stopped(world, report)
        on_disk = json.loads((tmp_path / "report.json").read_text())
        assert on_disk["status"] == "failed" and on_disk["stop"] == report["stop"]
    finally:
        world.close()


def test_a_crash_in_the_tick_stops_the_arm_and_reports(tmp_path, monkeypatch):
    real_tick, calls = StereoServo.tick, []

    def failing_tick(self, *a, **kw):
        calls.append(1)
        if len(calls) > 20:
            raise RuntimeError("solver exploded")
        return real_tick(self, *a, **kw)

    monkeypatch.setattr(StereoServo, "tick", failing_tick)
    world, exc = run_in_world(tmp_path)
    try:
        assert isinstance(exc, RuntimeError)
        report = json.loads((tmp_path / "report.json").read_text())
        assert report["status"] == "crashed" and "solver exploded" in report["stop_reason"]
        assert_stopped(world, report)
    finally:
        world.close()


def test_a_view_without_what_the_task_needs_is_a_failed_episode_not_a_crash(tmp_path, monkeypatch):
    """Perception that cannot find a point (here: the peg lost from the masks a few ticks
    in) ends the episode as failed with the reason, the arm stopped -- not as a crash."""
    from qpservo.perception.points import SemanticError

    real_tick, calls = StereoServo.tick, []

    def blind_tick(self, *a, **kw):
        calls.append(1)
        if len(calls) > 20:
            raise SemanticError("peg mask has no bottom edge in the left view")
        return real_tick(self, *a, **kw)

    monkeypatch.setattr(StereoServo, "tick", blind_tick)
    world, report = run_in_world(tmp_path)
    try:
        assert isinstance(report, dict), report
        assert report["status"] == "failed"
        assert report["stop_reason"].startswith("perception: SemanticError: peg mask")
        assert_stopped(world, report)
    finally:
        world.close()


def _start_run(out: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "egl"}
    cmd = [sys.executable, "-m", "qpservo.cli.main", "run", "tasks/cylinder.yaml"]
    cmd += ["--image-size", "320x240", "--no-video", "--quiet", "--out", str(out)]
    return subprocess.Popen(cmd, cwd=ROOT, env=env, stderr=subprocess.PIPE, text=True)


def _wait_for_phase(proc: subprocess.Popen, out: Path, name: str, timeout_s: float = 120):
    """Poll the flushed report until it shows phase ``name``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read()
        try:
            phases = json.loads((out / "report.json").read_text()).get("phases") or []
        except (FileNotFoundError, json.JSONDecodeError):
            phases = []
        if any(p["name"] == name for p in phases):
            return
        time.sleep(0.1)
    proc.kill()
    pytest.fail(f"phase {name!r} not reached in {timeout_s} s")


def test_sigterm_stops_the_arm_flushes_the_report_and_exits_143(tmp_path):
    proc = _start_run(tmp_path)
    try:
        _wait_for_phase(proc, tmp_path, "approach")
        time.sleep(0.5)  # the arm is moving
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 143, err
    assert "SIGTERM" in err and "Traceback" not in err
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["status"] == "terminated" and "SIGTERM" in report["stop_reason"]
    assert report["stop"]["still_after_s"] is not None and report["stop"]["still_after_s"] <= 0.5
    assert report["phases"][0]["name"] == "approach" and report["phases"][-1]["end_s"] is not None
    assert report["ticks"] > 0 and report["collisions_before_insertion"] is not None


def test_sigkill_leaves_the_last_flushed_report_valid_with_the_phases_reached(tmp_path):
    proc = _start_run(tmp_path)
    try:
        _wait_for_phase(proc, tmp_path, "alignment")
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
    finally:
        proc.kill()
    report = json.loads((tmp_path / "report.json").read_text())  # valid JSON
    assert report["status"] == "running" and "stop_reason" in report
    assert [p["name"] for p in report["phases"]][:2] == ["approach", "alignment"]
    assert report["phases"][0]["end_s"] is not None
