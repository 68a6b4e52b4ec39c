"""Common base for settings models: unknown keys are errors (typos never pass silently),
and so are non-finite numbers (``.inf``, ``.nan``) anywhere."""

from pydantic import BaseModel, ConfigDict


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
