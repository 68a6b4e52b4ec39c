"""``--executor ray``: the same results as the process pool, a lost worker retried once,
an episode lost twice reported; on a local ``ray.init(num_cpus=2)``."""

from __future__ import annotations

import pytest

from qpservo.run.pool import episode_pool
from qpservo.run.ray_pool import ClusterUnavailable, outcome, ray_episode_pool, require_ray
from qpservo.testing.cluster_jobs import always_die, die_once, seeded_job

JOBS = [{"seed": s, "trial": 1 + s % 3} for s in range(6)]


def test_missing_ray_names_the_extra(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ClusterUnavailable, match=r"qpservo\[cluster\]"):
        require_ray()


def test_ray_matches_the_pool_retries_a_lost_worker_and_reports_a_lost_episode(tmp_path):
    pytest.importorskip("ray")
    with episode_pool(2) as pool:
        local = [outcome(f) for f in [pool.submit(seeded_job, dict(j)) for j in JOBS]]
    with ray_episode_pool(num_cpus=2) as ray_pool:
        futures = [ray_pool.submit(seeded_job, dict(j)) for j in JOBS]
        retried = ray_pool.submit(die_once, {"seed": 3, "marker": str(tmp_path / "died")})
        lost = ray_pool.submit(always_die, {"seed": 4})
        remote = [outcome(f) for f in futures]
        again, gone = outcome(retried), outcome(lost)
    assert remote == local  # episode by episode
    assert (tmp_path / "died").exists()  # the first attempt did die ...
    assert again == seeded_job({"seed": 3, "marker": str(tmp_path / "died")})  # ... and ran again
    assert gone["status"] == "lost" and not gone["success"]
    assert "worker was lost" in gone["stop_reason"]


def _processes_titled(title: str) -> list[int]:
    from pathlib import Path

    pids = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and title in (proc / "cmdline").read_text(errors="replace"):
                pids.append(int(proc.name))
        except OSError:
            continue
    return pids


def test_an_exception_in_the_block_cancels_the_tasks_and_stops_ray():
    ray = pytest.importorskip("ray")
    import time

    from qpservo.testing.cluster_jobs import sleep_job

    with pytest.raises(KeyboardInterrupt):
        with ray_episode_pool(num_cpus=2) as pool:
            pool.submit(sleep_job, 120.0)
            deadline = time.monotonic() + 60
            while not _processes_titled("ray::sleep_job") and time.monotonic() < deadline:
                time.sleep(0.2)
            assert _processes_titled("ray::sleep_job"), "the task never started"
            raise KeyboardInterrupt
    assert not ray.is_initialized()
    deadline = time.monotonic() + 15
    while _processes_titled("ray::sleep_job") and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _processes_titled("ray::sleep_job")  # its worker was ended, not left running
