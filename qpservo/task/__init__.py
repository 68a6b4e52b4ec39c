"""Tasks: objects, phases and their relations, and the settings of every stage."""

from qpservo.task.loading import Problem, TaskError
from qpservo.task.spec import ObjectSpec, Phase, Task

__all__ = ["ObjectSpec", "Phase", "Problem", "Task", "TaskError"]
