"""The selector contract: one interface, one validated, frozen result type.

A selector looks at the first stereo pair and returns a :class:`Selection`:

* per object (``peg``, ``hole``) and per view (``left``, ``right``): up to 8 named
  feature points, exactly 4 named core points, and the chosen point, which names
  the semantic point it stands for (``peg_bottom_center`` / ``hole_top_center``,
  see :mod:`qpservo.perception.semantic`) and lists the candidates supporting it;
* one relation string per phase that the task leaves to the selector, already
  compiled once by the relations DSL (so a Selection never carries a relation the
  controller cannot compile).

Construction validates everything (finite points inside the image, counts, names,
both views, the same semantic point in both views, relations that compile with the
task's parameters); a Selection that exists is safe to hand to the controller.

Interface (``Selector`` protocol)::

    select(task, images: {"left": (H, W, 3) uint8, "right": ...}, *, seed=0,
           observation=None) -> Selection

``observation`` (from :func:`qpservo.perception.observe.observe`) can be passed in
when the caller already segmented the images; otherwise the selector computes it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Protocol, runtime_checkable

import numpy as np

import relations
from qpservo.errors import QPServoError
from qpservo.perception.semantic import DESCRIPTIONS, HOLE_POINT, PEG_POINT
from relations.names import VIEWS

OBJECTS = ("peg", "hole")
CHOSEN = {"peg": PEG_POINT, "hole": HOLE_POINT}
MAX_FEATURES = 8
N_CORE = 4
MAX_NAME = 64

UV = tuple[float, float]


class SelectionError(QPServoError, ValueError):
    """A selection is invalid or could not be made (what, where, what to do)."""


def _uv(p: Any, where: str, image_size: tuple[int, int]) -> UV:
    try:
        u, v = (float(x) for x in p)
    except (TypeError, ValueError):
        raise SelectionError(f"{where}: expected a point (u, v), got {p!r}") from None
    if not (math.isfinite(u) and math.isfinite(v)):
        raise SelectionError(f"{where}: point ({u}, {v}) is not finite")
    w, h = image_size
    if not (0 <= u < w and 0 <= v < h):
        raise SelectionError(f"{where}: point ({u:.1f}, {v:.1f}) is outside the {w}x{h} image")
    return (u, v)


def _name(n: Any, where: str) -> str:
    if not isinstance(n, str) or not n.strip() or len(n) > MAX_NAME:
        raise SelectionError(
            f"{where}: a point name must be a non-empty string of at most "
            f"{MAX_NAME} characters, got {n!r}"
        )
    if not n.isprintable():
        raise SelectionError(f"{where}: point name {n!r} has non-printable characters")
    return n.strip()


def _points(d: Any, where: str, image_size: tuple[int, int]) -> Mapping[str, UV]:
    if not isinstance(d, Mapping):
        raise SelectionError(f"{where}: expected a mapping name -> (u, v), got {type(d).__name__}")
    return MappingProxyType(
        {_name(k, where): _uv(p, f"{where}[{k!r}]", image_size) for k, p in d.items()}
    )


@dataclass(frozen=True)
class ChosenPoint:
    """The tracked point of one object in one view.

    semantic: the semantic point it stands for (``peg_bottom_center``, ...).
    label: what the selector called it (e.g. the LLM's ``"bottom_center"``).
    uv: (u, v) [px]. support: candidate points (u, v) that support it.
    """

    semantic: str
    label: str
    uv: UV
    support: tuple[UV, ...] = ()

    @property
    def description(self) -> str:
        return DESCRIPTIONS.get(self.semantic, self.semantic)


@dataclass(frozen=True)
class ObjectSelection:
    """Features (<= 8), core points (exactly 4) and the chosen point of one object/view."""

    features: Mapping[str, UV]
    core: Mapping[str, UV]
    chosen: ChosenPoint


def _object_selection(obj: str, view: str, sel: Any, image_size: tuple[int, int]):
    where = f"{obj}[{view}]"
    if not isinstance(sel, ObjectSelection):
        raise SelectionError(f"{where}: expected an ObjectSelection, got {type(sel).__name__}")
    feats = _points(sel.features, f"{where}.features", image_size)
    core = _points(sel.core, f"{where}.core", image_size)
    if not 1 <= len(feats) <= MAX_FEATURES:
        raise SelectionError(
            f"{where}.features: {len(feats)} points; give between 1 and {MAX_FEATURES}"
        )
    if len(core) != N_CORE:
        raise SelectionError(f"{where}.core: {len(core)} points; give exactly {N_CORE}")
    c = sel.chosen
    if not isinstance(c, ChosenPoint):
        raise SelectionError(f"{where}.chosen: expected a ChosenPoint")
    if c.semantic != CHOSEN[obj]:
        raise SelectionError(
            f"{where}.chosen: stands for {c.semantic!r}; the {obj} point must be "
            f"{CHOSEN[obj]!r} ({DESCRIPTIONS[CHOSEN[obj]]})"
        )
    chosen = ChosenPoint(
        semantic=c.semantic,
        label=_name(c.label, f"{where}.chosen.label"),
        uv=_uv(c.uv, f"{where}.chosen", image_size),
        support=tuple(_uv(p, f"{where}.chosen.support", image_size) for p in c.support),
    )
    return ObjectSelection(feats, core, chosen)


@dataclass(frozen=True)
class Selection:
    """What a selector hands to the controller (validated on construction).

    peg, hole: {view: ObjectSelection} for both views.
    relations: {phase name: relation text} for the task's ``from_selector`` phases.
    compiled: {phase name: relations.Compiled} (filled on construction).
    params: the task parameters the relations were compiled with.
    image_size: (width, height) [px]. backend: who made it (``geometric``, ``llm``,
    ``replay``, or ``llm+geometric`` when some parts fell back). requested: the backend
    the task asked for (None: the same). fallback: one line per part that fell back,
    saying why (empty: no fallback). sources: {part: backend} for the parts
    ``peg/left`` ... ``hole/right`` and ``relations`` (empty: all from ``backend``).
    notes: log lines (snaps, retries, fallbacks) worth showing in the run log.
    """

    peg: Mapping[str, ObjectSelection]
    hole: Mapping[str, ObjectSelection]
    relations: Mapping[str, str]
    image_size: tuple[int, int]
    params: Mapping[str, float] = field(default_factory=dict)
    backend: str = "?"
    notes: tuple[str, ...] = ()
    compiled: Mapping[str, Any] = field(default_factory=dict)
    requested: str | None = None
    fallback: tuple[str, ...] = ()
    sources: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        w, h = (int(x) for x in self.image_size)
        if w <= 0 or h <= 0:
            raise SelectionError(f"image_size must be positive, got {self.image_size}")
        size = (w, h)
        object.__setattr__(self, "image_size", size)
        for obj in OBJECTS:
            per_view = getattr(self, obj)
            if not isinstance(per_view, Mapping) or set(per_view) != set(VIEWS):
                got = sorted(per_view) if isinstance(per_view, Mapping) else per_view
                raise SelectionError(
                    f"{obj}: both views must be given (keys 'left' and 'right'), got {got}"
                )
            checked = {v: _object_selection(obj, v, per_view[v], size) for v in VIEWS}
            object.__setattr__(self, obj, MappingProxyType(checked))
        params = {str(k): float(v) for k, v in dict(self.params).items()}
        rel: dict[str, str] = {}
        comp: dict[str, Any] = {}
        if not isinstance(self.relations, Mapping):
            raise SelectionError("relations: expected a mapping phase name -> relation text")
        for phase, text in self.relations.items():
            if not isinstance(text, str):
                raise SelectionError(f"relations[{phase!r}]: expected a string, got {text!r}")
            try:
                comp[phase] = relations.compile(text, params=params)
            except relations.RelationError as exc:
                raise SelectionError(f"relations[{phase!r}] rejected by the DSL: {exc}") from exc
            rel[phase] = text
        object.__setattr__(self, "relations", MappingProxyType(rel))
        object.__setattr__(self, "compiled", MappingProxyType(comp))
        object.__setattr__(self, "params", MappingProxyType(params))
        object.__setattr__(self, "notes", tuple(str(n) for n in self.notes))
        object.__setattr__(self, "fallback", tuple(" ".join(str(n).split()) for n in self.fallback))
        object.__setattr__(
            self, "sources", MappingProxyType({str(k): str(v) for k, v in self.sources.items()})
        )
        if self.requested is None:
            object.__setattr__(self, "requested", self.backend)

    @property
    def fell_back(self) -> bool:
        """Some part of the selection is not what the requested backend chose."""
        return bool(self.fallback)

    def point(self, obj: str, view: str) -> np.ndarray:
        """The chosen point of ``obj`` in ``view``, shape (2,) [px]."""
        return np.array(getattr(self, obj)[view].chosen.uv)

    def targets(self) -> dict[str, np.ndarray]:
        """{view: [u_peg, v_peg, u_hole, v_hole]} of the chosen points, each (4,) [px]."""
        return {v: np.concatenate([self.point("peg", v), self.point("hole", v)]) for v in VIEWS}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (for run reports and transcripts)."""

        def obj(o: ObjectSelection) -> dict[str, Any]:
            return {
                "features": {k: list(p) for k, p in o.features.items()},
                "core": {k: list(p) for k, p in o.core.items()},
                "chosen": {
                    "semantic": o.chosen.semantic,
                    "label": o.chosen.label,
                    "uv": list(o.chosen.uv),
                    "support": [list(p) for p in o.chosen.support],
                    "description": o.chosen.description,
                },
            }

        return {
            "backend": self.backend,
            "image_size": list(self.image_size),
            "peg": {v: obj(self.peg[v]) for v in VIEWS},
            "hole": {v: obj(self.hole[v]) for v in VIEWS},
            "relations": dict(self.relations),
            "params": dict(self.params),
            "notes": list(self.notes),
            "requested": self.requested,
            "fallback": list(self.fallback),
            "sources": dict(self.sources),
        }


def selector_phases(task: Any) -> list[Any]:
    """The task's phases whose relation the selector writes."""
    return [p for p in task.phases if p.from_selector]


@runtime_checkable
class Selector(Protocol):
    name: str

    def select(
        self, task: Any, images: Mapping[str, np.ndarray], *, seed: int = 0, observation=None
    ) -> Selection: ...
