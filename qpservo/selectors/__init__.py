"""Selectors: pick the tracked peg/hole points and write the phase relations.

One interface (``select(task, images, *, seed=0, observation=None) -> Selection``),
one validated result type (:class:`Selection`), three backends:

* ``geometric`` (default, offline): :class:`GeometricSelector`;
* ``llm``: any OpenAI-compatible chat endpoint, :class:`LLMSelector`;
* ``replay``: a transcript recorded by ``llm``, :class:`ReplaySelector`.

``make_selector(task)`` builds the one the task's ``selector.backend`` names.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from qpservo.selectors.base import (
    ChosenPoint,
    ObjectSelection,
    Selection,
    SelectionError,
    Selector,
)
from qpservo.selectors.geometric import GeometricSelector
from qpservo.selectors.llm import EndpointDown, LLMFailure, LLMSelector
from qpservo.selectors.replay import ReplaySelector


def make_selector(task: Any, *, progress: Callable[[str], None] | None = None) -> Selector:
    """The selector named by ``task.selector.backend`` (``progress(line)``: the llm
    backend's lines while it waits for the model)."""
    backend = task.selector.backend
    if backend == "geometric":
        return GeometricSelector()
    if backend == "llm":
        return LLMSelector(progress=progress)
    if backend == "replay":
        return ReplaySelector.from_task(task)
    raise SelectionError(f"unknown selector backend {backend!r} (geometric, llm, replay)")


def select(task: Any, images: Any, *, seed: int = 0, observation: Any = None) -> Selection:
    """Run the task's selector on a stereo pair {'left': img, 'right': img}."""
    return make_selector(task).select(task, images, seed=seed, observation=observation)


__all__ = [
    "ChosenPoint",
    "EndpointDown",
    "GeometricSelector",
    "LLMFailure",
    "LLMSelector",
    "ObjectSelection",
    "ReplaySelector",
    "Selection",
    "SelectionError",
    "Selector",
    "make_selector",
    "select",
]
