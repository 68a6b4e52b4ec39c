"""Small picklable jobs for testing the bench executors (no episode, no MuJoCo).

Module-level functions, so a process pool or a Ray worker imports them by name.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def seeded_job(job: dict) -> dict:
    """A report-like dict drawn from ``job["seed"]``: the same on any worker."""
    rng = np.random.default_rng(job["seed"])
    err = rng.normal(size=200)
    return {"success": bool(err.mean() > 0), "error_px": float(np.abs(err).mean()), **job}


def die_once(job: dict) -> dict:
    """Kill its own worker process the first time (``job["marker"]`` not yet there), then
    behave like :func:`seeded_job` when run again."""
    marker = Path(job["marker"])
    if not marker.exists():
        marker.write_text("died once\n")
        os._exit(1)
    return seeded_job(job)


def always_die(job: dict) -> dict:
    """Kill its own worker process every time."""
    os._exit(1)


def sleep_job(seconds: float) -> float:
    """Sleep ``seconds`` [s] (a long episode stand-in)."""
    import time

    time.sleep(seconds)
    return seconds


def port_job(job: dict) -> dict:
    """An eye-in-hand bench job's stand-in: a report drawn from ``job["seed"]`` that names
    the process it ran in (``pid``) and whether that is a Ray worker (``in_ray``)."""
    import sys

    ray = sys.modules.get("ray")
    in_ray = ray is not None and ray.is_initialized()
    return {**seeded_job({"seed": job["seed"]}), "pid": os.getpid(), "in_ray": in_ray}
