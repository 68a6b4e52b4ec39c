"""Tasks: objects, phases and their relations, and the settings of every stage."""

from qpservo.task.spec import ObjectSpec, Phase, Problem, Task, TaskError

__all__ = ["ObjectSpec", "Phase", "Problem", "Task", "TaskError"]
