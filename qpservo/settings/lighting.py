"""The lighting regime of a scene (``scene.lighting``): one of the named, seeded presets
that the simulated worlds, the dataset generator and the benches share.

In a task file either a name or a mapping::

    scene:
      lighting: dark                 # the preset, seeded by the episode's seed
      lighting: {preset: flicker, seed: 7}

The presets (implemented in ``sim.lighting``; the controller never reads them):
nominal, bright (saturating highlights), dark, coloured, glare (one strong, low light and
shiny materials), flicker (the lights' intensity varies during the run), occluder (a hose
passes over part of the target, then moves on), defocus, motion_blur, noise (sensor
noise and JPEG).
"""

from __future__ import annotations

from typing import Any, Literal, get_args

from pydantic import Field, model_validator

from qpservo.settings.base import Section

PresetName = Literal[
    "nominal",
    "bright",
    "dark",
    "coloured",
    "glare",
    "flicker",
    "occluder",
    "defocus",
    "motion_blur",
    "noise",
]
LIGHTING_PRESETS: tuple[str, ...] = get_args(PresetName)


class LightingSettings(Section):
    """``preset``: the regime's name; ``seed``: the draw of its parameters (None: the
    episode's seed, so a bench's episodes see different draws of the same regime)."""

    preset: PresetName = "nominal"
    seed: int | None = Field(None, ge=0)

    @model_validator(mode="before")
    @classmethod
    def _from_name(cls, data: Any) -> Any:
        if isinstance(data, str):
            return {"preset": data}
        return data
