"""Every exit of a real-cell episode ends in speedStop, then stopScript and disconnect.

The whole runner (``run_episode``: world, selector, tracker, controller, safety layer) runs
against the scripted ur_rtde double and fake cameras serving rendered images
(``qpservo.testing.synth``) at 30 Hz on a virtual clock; nothing simulates physics.
"""

from __future__ import annotations

import os
import signal

import cv2
import numpy as np
import pytest

from qpservo.run.runner import EpisodeOptions, run_episode
from qpservo.run.safety import Terminated, terminate_on_signals
from qpservo.task.spec import Task
from qpservo.testing import synth
from qpservo.testing.ur_rtde_double import (
    Double,
    FakeVideoCapture,
    Script,
    install,
    virtual_time,
)

Q0 = np.array([1.7868, -1.4106, 1.529, -1.6892, -1.5708, 0.216])  # trial-1 start [rad]


def _task(release_only: bool = False) -> Task:
    task = Task.from_yaml("tasks/cylinder.yaml")
    hw = task.hardware.model_copy(update={"robot_host": "192.0.2.10"})  # TEST-NET address
    update: dict = {"hardware": hw}
    if release_only:
        update["phases"] = [p for p in task.phases if p.kind == "release"]
    return task.model_copy(update=update)


@pytest.fixture(scope="module")
def views() -> dict[str, np.ndarray]:
    scene = synth.Scene()
    return {
        "left": synth.render(scene, synth.LEFT, noise=2.0, seed=1)[0],
        "right": synth.render(scene, synth.RIGHT, noise=2.0, seed=2)[0],
    }


def _run(monkeypatch, tmp_path, views, script: Script, *, release_only=False, fail_grab_at=None):
    double = Double(Q0, script)
    install(monkeypatch, double)
    virtual_time(monkeypatch)
    caps: list[FakeVideoCapture] = []

    def factory(source):
        side = "left" if source == 0 else "right"
        cap = FakeVideoCapture(views[side], fail_grab_at=fail_grab_at if side == "left" else None)
        caps.append(cap)
        return cap

    monkeypatch.setattr(cv2, "VideoCapture", factory)
    opts = EpisodeOptions(world="ur_rtde", video=False, progress=False, plots=False, max_time_s=20)
    report, error = None, None
    try:
        report = run_episode(_task(release_only), out_dir=tmp_path, options=opts)
    except BaseException as exc:  # noqa: BLE001 - the test inspects what escaped
        error = exc
    return double, caps, report, error


def _check_ends_stopped(double: Double, caps) -> None:
    names = double.log.names("control")
    assert names[:3] == ["__init__", "setWatchdog", "zeroFtSensor"]
    assert names[-2:] == ["stopScript", "disconnect"]
    last_speedj = max((i for i, n in enumerate(names) if n == "speedJ"), default=-1)
    stops = [i for i, n in enumerate(names) if n == "speedStop" and i > last_speedj]
    assert stops, "no speedStop after the last speedJ"
    assert stops[0] < names.index("stopScript")
    assert double.log.names("receive")[-1] == "disconnect"
    assert np.allclose(double.arm.qd, 0.0)
    assert caps and all(c.released for c in caps)


def test_success_path_ends_in_speedstop_then_stopscript(monkeypatch, tmp_path, views):
    double, caps, report, error = _run(monkeypatch, tmp_path, views, Script(), release_only=True)
    assert error is None, error
    assert report["status"] == "ok"
    _check_ends_stopped(double, caps)
    assert report["stop"]["still_after_s"] is not None  # the double's arm came to rest


@pytest.mark.parametrize(
    ("name", "script", "status", "escapes", "reason"),
    [
        ("exception", Script(at={"getActualQ": (3, RuntimeError("RTDE lost"))}), "crashed",
         RuntimeError, "RTDE lost"),
        ("ctrl-c", Script(at={"getActualQ": (3, KeyboardInterrupt())}), "interrupted",
         KeyboardInterrupt, "Ctrl-C"),
        ("protective stop", Script(protective_after=3), "failed", None, "protective stop"),
    ],
)  # fmt: skip
def test_exit_paths_end_in_speedstop(monkeypatch, tmp_path, views, name, script, status, escapes,
                                     reason):  # fmt: skip
    double, caps, report, error = _run(monkeypatch, tmp_path, views, script)
    if escapes is None:
        assert error is None, error
    else:
        assert isinstance(error, escapes), (error, report and report["stop_reason"])
    saved = __import__("json").loads((tmp_path / "report.json").read_text())
    assert saved["status"] == status
    assert reason in saved["stop_reason"]
    assert "speedJ" in double.log.names("control")  # it did servo before the exit
    _check_ends_stopped(double, caps)


def test_sigterm_ends_in_speedstop(monkeypatch, tmp_path, views):
    script = Script(at={"getActualQ": (3, lambda: os.kill(os.getpid(), signal.SIGTERM))})
    with terminate_on_signals():
        double, caps, report, error = _run(monkeypatch, tmp_path, views, script)
    assert isinstance(error, Terminated) and error.exit_code == 143
    saved = __import__("json").loads((tmp_path / "report.json").read_text())
    assert saved["status"] == "terminated"
    _check_ends_stopped(double, caps)


def test_lost_camera_ends_in_speedstop(monkeypatch, tmp_path, views):
    double, caps, report, error = _run(monkeypatch, tmp_path, views, Script(), fail_grab_at=3)
    assert error is None, error
    assert report["status"] == "failed"
    assert "camera 'left': grab failed" in report["stop_reason"]
    _check_ends_stopped(double, caps)


def test_a_diverged_estimate_is_a_safe_stop_not_a_crash(monkeypatch, tmp_path, views):
    """A point the loop projects falls behind an estimated camera (a camera estimate gone
    wrong, e.g. learned from an occluder the tracker latched onto): the episode stops the
    arm and fails with the reason, instead of crashing."""
    import qpservo.run.hole as hole  # the camera-motion check projects the kinematic point
    from qpservo.model.camera import BehindCamera

    calls = {"n": 0}
    real = hole.project

    def project(M, p):
        calls["n"] += 1
        if calls["n"] > 6:
            raise BehindCamera(f"point {p} is behind the camera (depth -0.001 <= 0)")
        return real(M, p)

    monkeypatch.setattr(hole, "project", project)
    double, caps, report, error = _run(monkeypatch, tmp_path, views, Script())
    assert error is None, error
    assert report["status"] == "failed"
    assert "the camera estimate diverged" in report["stop_reason"]
    assert "speedJ" in double.log.names("control")
    _check_ends_stopped(double, caps)
