"""Frozen dataclasses that a control tick makes several of, built in one step.

A frozen dataclass's generated ``__init__`` sets every field through ``object.__setattr__``
(~0.1 us a field); :func:`one_step_init` replaces it by one that fills the instance's
``__dict__`` at once. Same signature, defaults, ``default_factory``, ``__post_init__``,
``repr``, ``eq`` and immutability (assigning a field still raises
``dataclasses.FrozenInstanceError``); ``functools.cached_property`` keeps working.

Example::

    @one_step_init
    @dataclass(frozen=True)
    class Record:
        x: np.ndarray
        status: str = "optimal"
"""

from __future__ import annotations

import dataclasses
from typing import TypeVar

T = TypeVar("T")


def one_step_init(cls: type[T]) -> type[T]:
    """Give the frozen dataclass ``cls`` an ``__init__`` that fills ``__dict__`` at once."""
    if not dataclasses.is_dataclass(cls) or not cls.__dataclass_params__.frozen:  # type: ignore[attr-defined]
        raise TypeError(f"{cls.__name__}: one_step_init is for frozen dataclasses")
    if "__slots__" in cls.__dict__:
        raise TypeError(f"{cls.__name__}: one_step_init needs an instance __dict__ (no slots)")
    fields = [f for f in dataclasses.fields(cls) if f.init]
    env: dict[str, object] = {"_MISSING": dataclasses.MISSING}
    params, body = [], []
    for f in fields:
        if f.default is not dataclasses.MISSING:
            env[f"_d_{f.name}"] = f.default
            params.append(f"{f.name}=_d_{f.name}")
        elif f.default_factory is not dataclasses.MISSING:
            env[f"_f_{f.name}"] = f.default_factory
            params.append(f"{f.name}=_MISSING")
            body.append(f"    if {f.name} is _MISSING: {f.name} = _f_{f.name}()")
        else:
            params.append(f.name)
        if f.kw_only:
            raise TypeError(f"{cls.__name__}.{f.name}: keyword-only fields are not supported")
    items = ", ".join(f"{f.name!r}: {f.name}" for f in fields)
    body.append(f"    self.__dict__.update({{{items}}})")
    if hasattr(cls, "__post_init__"):
        body.append("    self.__post_init__()")
    src = f"def __init__(self, {', '.join(params)}):\n" + "\n".join(body) + "\n"
    exec(src, env)  # the way dataclasses itself makes __init__
    init = env["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"  # type: ignore[attr-defined]
    setattr(cls, "__init__", init)  # noqa: B010 (a method set on the class)
    return cls
