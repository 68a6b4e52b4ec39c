"""Resumable training state (PyTorch; the ``train`` extra): the model, the optimiser, the
learning-rate schedule, the batch generator's state, the step and the losses so far, in
one ``torch.save`` file written atomically (a stopped run loses at most the steps since
the last save)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch


class CheckpointError(RuntimeError):
    """A checkpoint cannot be used for this run (which file, why, what to do)."""


def save(
    path: str | Path,
    *,
    model,
    opt,
    sched,
    gen: np.random.Generator,
    step: int,
    losses: list[float],
    config: dict,
) -> None:
    """Write the state after ``step`` completed steps to ``path`` (via a temporary file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(
        {
            "model": model.state_dict(),
            "opt": opt.state_dict(),
            "sched": sched.state_dict(),
            "gen": gen.bit_generator.state,
            "step": step,
            "losses": list(losses),
            "config": dict(config),
        },
        tmp,
    )
    os.replace(tmp, path)


def load(path: str | Path) -> dict:
    """The saved state (``model``, ``opt``, ``sched``, ``gen``, ``step``, ``losses``,
    ``config``)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} not found")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - torch raises many kinds on a bad file
        raise CheckpointError(f"checkpoint {path} cannot be read: {exc!r}") from exc
    missing = {"model", "opt", "sched", "gen", "step", "losses", "config"} - set(state)
    if missing:
        raise CheckpointError(f"checkpoint {path} lacks {sorted(missing)}")
    return state


def check_same_run(state: dict, config: dict, path: str | Path) -> None:
    """A resumed run must have the saved run's settings (other than ``steps`` beyond the
    saved step is still an error: the schedule's length is part of the state)."""
    diff = {
        k: (state["config"].get(k), v) for k, v in config.items() if state["config"].get(k) != v
    }
    if diff:
        raise CheckpointError(
            f"checkpoint {path} was saved by a run with other settings {diff} (saved, now); "
            "resume with the same options or start a new --checkpoint file"
        )
