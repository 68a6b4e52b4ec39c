"""qpservo: calibration-free, constraint-safe visual servoing.

The public API (imported on first use, so ``import qpservo`` stays light)::

    from qpservo import Task, Phase, ObjectSpec, EpisodeOptions, run_episode
    from qpservo import StereoServo, Goal, RobotModel, QPServoError
    import relations; relations.compile("|u_peg - u_hole| < 50")

Packages by concept: ``model`` (camera, kinematics, estimator), ``control`` (laws, servo),
``qp`` (one constraint kind per module, build/solve), ``task``, ``phases``, ``perception``,
``selectors``, ``run`` (episode loop, runner, report, bench), ``cli``, ``settings``,
``testing`` (helpers shared by the tests and the benchmarks).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_EXPORTS = {
    "Task": "qpservo.task.spec",
    "Phase": "qpservo.task.spec",
    "ObjectSpec": "qpservo.task.spec",
    "TaskError": "qpservo.task.loading",
    "EpisodeOptions": "qpservo.run.runner",
    "run_episode": "qpservo.run.runner",
    "run_episode_file": "qpservo.run.runner",
    "StereoServo": "qpservo.control.servo",
    "Goal": "qpservo.control.goal",
    "TickRecord": "qpservo.control.record",
    "RobotModel": "qpservo.model.kinematics",
    "ControllerSettings": "qpservo.settings.controller",
    "QPServoError": "qpservo.errors",
    "InfeasibleTick": "qpservo.qp.solve",
}

__all__ = [
    "ControllerSettings",
    "EpisodeOptions",
    "Goal",
    "InfeasibleTick",
    "ObjectSpec",
    "Phase",
    "QPServoError",
    "RobotModel",
    "StereoServo",
    "Task",
    "TaskError",
    "TickRecord",
    "__version__",
    "run_episode",
    "run_episode_file",
]

if TYPE_CHECKING:
    from qpservo.control.goal import Goal
    from qpservo.control.record import TickRecord
    from qpservo.control.servo import StereoServo
    from qpservo.errors import QPServoError
    from qpservo.model.kinematics import RobotModel
    from qpservo.qp.solve import InfeasibleTick
    from qpservo.run.runner import EpisodeOptions, run_episode, run_episode_file
    from qpservo.settings.controller import ControllerSettings
    from qpservo.task.loading import TaskError
    from qpservo.task.spec import ObjectSpec, Phase, Task


assert set(__all__) == {"__version__", *_EXPORTS}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'qpservo' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
