"""Task files as the reduced end-to-end tests run them."""

from __future__ import annotations

from qpservo.task.spec import Task


def small_task(path: str = "tasks/cylinder.yaml") -> Task:
    """A task for 320x240 images: its pixel parameters halve too."""
    t = Task.from_yaml(path)
    return t.model_copy(update={"params": {k: v / 2 for k, v in t.params.items()}})
