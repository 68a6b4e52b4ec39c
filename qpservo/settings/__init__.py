"""Typed settings sections of a task file, one module per concern.

Each section is a pydantic model with defaults, so a task file only writes what
differs. ``qpservo.task.spec.Task`` composes them.
"""

from qpservo.settings.controller import ControllerSettings
from qpservo.settings.perception import PerceptionSettings, SelectorSettings
from qpservo.settings.scene import SceneSettings

__all__ = ["ControllerSettings", "PerceptionSettings", "SceneSettings", "SelectorSettings"]
