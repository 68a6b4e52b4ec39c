"""An offline "model" for the LLM selector: the geometric selector answering its prompts.

``GeometricChat`` is a :class:`~qpservo.selectors.chat.ChatClient` that answers the
LLM selector's object and relation prompts with the geometric selector's choices, in
the reply format a model is asked for. Run through :class:`LLMSelector` (parsing,
snapping, validation, the DSL) with recording on, it yields a real transcript, which
the ``replay`` backend plays back: that is how a bench run is recorded and reproduced
without a network (``qpservo run/bench --record``, then ``--selector replay``).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from qpservo.perception.observe import observe
from qpservo.selectors.base import Selection
from qpservo.selectors.geometric import GeometricSelector
from qpservo.selectors.llm import LLMSelector
from qpservo.selectors.vision import message_text
from relations.names import VIEWS

_OBJECT = re.compile(r"\b(peg|hole) candidate points \(AKAZE\)")
_VIEW = re.compile(r"this is the (left|right) camera")
_CANDIDATE = re.compile(r"u=(-?[0-9.]+), v=(-?[0-9.]+)")


def _copy_from(
    listed: np.ndarray, points: Mapping[str, tuple[float, float]], n: int
) -> dict[str, tuple[float, float]]:
    """Each point replaced by the nearest listed candidate, as a model is asked to copy
    points from the list; ``n`` distinct candidates (nearest unused ones fill in)."""
    if len(listed) == 0:
        return dict(points)
    out: dict[str, tuple[float, float]] = {}
    used: set[int] = set()
    for name, uv in points.items():
        order = np.argsort(np.linalg.norm(listed - np.asarray(uv), axis=1))
        i = next((int(k) for k in order if int(k) not in used), None)
        if i is not None:
            used.add(i)
            out[name] = (float(listed[i, 0]), float(listed[i, 1]))
    for k in range(len(listed)):
        if len(out) >= n:
            break
        if k not in used:
            used.add(k)
            out[f"point_{k}"] = (float(listed[k, 0]), float(listed[k, 1]))
    return out


def _points(d: Mapping[str, tuple[float, float]]) -> str:
    return ", ".join(f'"{k}": ({u:.3f}, {v:.3f})' for k, (u, v) in d.items())


class GeometricChat:
    """Answers the LLM selector's prompts from a geometric :class:`Selection`."""

    def __init__(self, selection: Selection) -> None:
        self.selection = selection

    def complete(
        self, messages: list[dict[str, Any]], *, seed: int = 0, schema: dict | None = None
    ) -> str:
        prompt = next(message_text(m) for m in messages if m.get("role") == "user")
        obj = _OBJECT.search(prompt)
        if obj is not None:
            view = _VIEW.search(prompt)
            if view is None:
                raise ValueError("object prompt does not name its camera (left/right)")
            o = getattr(self.selection, obj.group(1))[view.group(1)]
            name = obj.group(1)
            listed = np.array(
                [(float(u), float(v)) for u, v in _CANDIDATE.findall(prompt[obj.end() :])]
            ).reshape(-1, 2)
            features = _copy_from(listed, o.features, len(o.features))
            core = _copy_from(listed, o.core, len(o.core))
            return (
                f"```\n{name}_feature_points = {{{_points(features)}}}\n"
                f"{name}_core_points = {{{_points(core)}}}\n```"
            )
        lines = []
        for side in VIEWS:
            for obj_name in ("peg", "hole"):
                c = getattr(self.selection, obj_name)[side].chosen
                lines.append(f"{obj_name}_feature_{side} = {{{_points({c.label: c.uv})}}}")
        rel = ",\n".join(f'  "{k}": "{v}"' for k, v in self.selection.relations.items())
        lines.append(f"relations = {{\n{rel}}}")
        return "```\n" + "\n".join(lines) + "\n```"


class RecordedGeometricSelector:
    """The geometric selector's choice, made through the LLM path and saved as a
    transcript at ``record`` (replayable by the ``replay`` backend)."""

    name = "geometric"

    def __init__(self, record: str | Path) -> None:
        self.record = Path(record)

    def select(self, task: Any, images: Any, *, seed: int = 0, observation: Any = None):
        obs = observation if observation is not None else observe(task, images)
        geo = GeometricSelector().select(task, images, seed=seed, observation=obs)
        llm = LLMSelector(GeometricChat(geo), name="geometric")
        try:
            return llm.select(task, images, seed=seed, observation=obs)
        finally:
            if llm.transcript is not None:
                self.record.parent.mkdir(parents=True, exist_ok=True)
                llm.transcript.save(self.record)
