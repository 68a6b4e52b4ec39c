"""The eye-in-hand bench (``qpservo bench tasks/refuel_port.yaml``) on the bench's executor:
the process pool or Ray (``--executor``); its lighting bench refuses Ray in one line."""

import json
import os

import pytest

import qpservo.cli.port as port
from qpservo.cli.main import main
from qpservo.testing.cluster_jobs import port_job, seeded_job


def _bench(tmp_path, monkeypatch, *extra):
    monkeypatch.setattr(port, "_job", port_job)  # no MuJoCo: the executor is under test
    out = tmp_path / "bench"
    argv = ["bench", "tasks/refuel_port.yaml", "--reps", "3", "--out", str(out), *extra]
    assert main(argv) == 0
    return json.loads((out / "episodes.json").read_text())


@pytest.mark.parametrize("executor", ["pool", "ray"])
def test_the_eye_in_hand_bench_runs_on_the_chosen_executor(tmp_path, monkeypatch, executor):
    if executor == "ray":
        ray = pytest.importorskip("ray")
    eps = _bench(tmp_path, monkeypatch, "--executor", executor, "--workers", "2")
    assert sorted(e["seed"] for e in eps) == [0, 1, 2]
    for e in eps:  # each episode ran in a worker, with its own seeded numbers
        assert e["report"]["pid"] != os.getpid()
        assert e["report"]["error_px"] == seeded_job({"seed": e["seed"]})["error_px"]
        assert e["report"]["in_ray"] is (executor == "ray")
    if executor == "ray":
        assert not ray.is_initialized()  # the local Ray the bench started is stopped


def test_one_worker_runs_in_process(tmp_path, monkeypatch):
    eps = _bench(tmp_path, monkeypatch, "--workers", "1")
    assert {e["report"]["pid"] for e in eps} == {os.getpid()}


def test_the_lighting_bench_refuses_ray_in_one_line(tmp_path, capsys):
    argv = ["bench", "tasks/refuel_port.yaml", "--lighting", "bright", "--executor", "ray",
            "--out", str(tmp_path / "b")]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--executor ray is not supported" in err
