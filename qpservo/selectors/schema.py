"""JSON schemas of the selector's answers, for ``response_format`` structured output.

OpenAI's strict mode needs fixed keys, every property required and no extra ones,
so named points are lists of ``{"name", "u", "v"}`` (or ``{"name", "number"}`` when
the prompt numbered the points); :mod:`qpservo.selectors.reply` reads those forms.
"""

from __future__ import annotations

from typing import Any

from qpservo.selectors.base import VIEWS


def _obj(props: dict[str, Any]) -> dict[str, Any]:
    return {
        "type": "object",
        "properties": props,
        "required": list(props),
        "additionalProperties": False,
    }


def _named_point(numbered: bool) -> dict[str, Any]:
    if numbered:
        return _obj({"name": {"type": "string"}, "number": {"type": "integer"}})
    return _obj({"name": {"type": "string"}, "u": {"type": "number"}, "v": {"type": "number"}})


def response_format(name: str, schema: dict[str, Any]) -> dict[str, Any]:
    """The ``response_format`` request field for ``schema``."""
    return {"type": "json_schema", "json_schema": {"name": name, "schema": schema, "strict": True}}


def object_schema(obj: str, *, numbered: bool) -> dict[str, Any]:
    """``{"<obj>_feature_points": [...], "<obj>_core_points": [...]}``."""
    pts = {"type": "array", "items": _named_point(numbered)}
    return _obj({f"{obj}_feature_points": pts, f"{obj}_core_points": pts})


def relation_schema(phases: list[str]) -> dict[str, Any]:
    """The chosen point per object and view (by number) and one relation per phase."""
    props: dict[str, Any] = {
        f"{o}_feature_{v}": _named_point(True) for v in VIEWS for o in ("peg", "hole")
    }
    props["relations"] = _obj({p: {"type": "string"} for p in phases})
    return _obj(props)
