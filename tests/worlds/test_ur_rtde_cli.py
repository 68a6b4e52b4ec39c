"""``qpservo run tasks/cylinder.yaml --world ur_rtde --dry-run``: the plan, nothing opened;
``--viewer`` errors before the world opens."""

from __future__ import annotations

import sys

import cv2

from qpservo.cli.main import main


def test_dry_run_prints_the_plan_and_connects_to_nothing(monkeypatch, capsys):
    for name in ("rtde_control", "rtde_receive", "rtde_io"):
        monkeypatch.setitem(sys.modules, name, None)  # an import would fail
    monkeypatch.setattr(cv2, "VideoCapture", None)  # so would opening a camera
    code = main(["run", "tasks/cylinder.yaml", "--world", "ur_rtde", "--dry-run"])
    out = capsys.readouterr().out
    assert code == 0
    for text in (
        "host                 NOT SET",
        "speedJ(qd, 3 rad/s^2, 0.0333 s)",
        "speedStop(10 rad/s^2)",
        "setWatchdog(10 Hz)",
        "|F_tcp| > 10 N before insertion",
        "left   source 0",
        "insertion  insertion  |u_peg - u_hole| < 3",
    ):
        assert text in out, text


def test_dry_run_of_the_simulator_is_refused(capsys):
    assert main(["run", "tasks/cylinder.yaml", "--dry-run"]) == 2
    assert "has no dry run" in capsys.readouterr().err


def test_bad_viewer_is_refused_before_the_world_opens(tmp_path, capsys, monkeypatch):
    import qpservo.run.runner as runner

    monkeypatch.setattr(runner, "open_world", lambda *a, **k: (_ for _ in ()).throw(AssertionError))
    argv = ["run", "tasks/cylinder.yaml", "--out", str(tmp_path), "--viewer", "viser"]
    assert main(argv) == 2
    assert "rerun or rerun:FILE.rrd" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "rerun", None)
    assert main([*argv[:-1], "rerun"]) == 2
    assert "qpservo[viewer]" in capsys.readouterr().err


def test_dry_run_of_an_eye_in_hand_task_runs_nothing(capsys):
    assert main(["run", "tasks/refuel_port.yaml", "--dry-run"]) == 2
    assert "--dry-run is for stereo tasks" in capsys.readouterr().err
