"""Task files: what to insert where, in which phases, under which relations.

A task is declared in Python or loaded from YAML (:meth:`Task.from_yaml`). Each
phase's relation is a DSL string (see :mod:`relations`), given literally
(``relation:``) or marked ``from_selector: true`` so the selector writes it
(the geometric selector fills the phase's ``template``). A ``release`` phase
needs neither. Literal relations and templates are compiled with the task's
``params`` when the task is built, so a bad relation fails at load time, with
the file, the key path and the reason::

    tasks/bad.yaml: 1 problem
      phases[2].relation (line 31): not convex at character 0: |...| enters this comparison ...
          |u_peg - u_hole| > 3
          ^^^^^^^^^^^^^^^^

Declaring a task in Python::

    from qpservo.task.spec import ObjectSpec, Phase, Task

    task = Task(
        name="cylinder",
        description="Insert the green cylinder peg into the red fixture.",
        peg=ObjectSpec.peg("cylinder", 0.040),
        hole=ObjectSpec.hole("cylinder", 0.045, depth_m=0.045),
        params={"delta": 100, "lateral": 50},
        phases=[
            Phase.selected("approach", "|u_peg - u_hole| < lateral and v_peg < v_hole - delta"),
            Phase.selected("alignment", "u_peg = u_hole and v_peg = v_hole - 30"),
            Phase.literal("insertion", "|u_peg - u_hole| < 3"),
            Phase.release(),
        ],
    )
    task.compile_phase("insertion").A        # (4, 8) rows A s <= b
    task.to_yaml("tasks/mine.yaml")
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, get_args

from pydantic import Field, ValidationError, model_validator

import relations
from qpservo.settings import ControllerSettings, PerceptionSettings, SceneSettings, SelectorSettings
from qpservo.settings.base import Section
from qpservo.settings.hardware import HardwareSettings
from qpservo.task.loading import (
    Problem,
    RelationProblems,
    TaskError,
    problems_from_validation,
    validate_as,
    yaml_line_index,
)

PhaseKind = Literal["approach", "alignment", "insertion", "release"]
Shape = Literal["cylinder", "square", "hexagon"]
PHASE_KINDS: tuple[str, ...] = get_args(PhaseKind)

_GREEN = (0.1, 0.75, 0.15, 1.0)
_RED = (0.8, 0.1, 0.1, 1.0)


# --------------------------------------------------------------------------- models
class ObjectSpec(Section):
    """A peg or a hole fixture. ``size_m``: diameter (cylinder), side (square, hexagon)."""

    shape: Shape
    size_m: float = Field(gt=0)
    length_m: float = Field(0.08, gt=0, description="peg length, or hole depth [m]")
    rgba: tuple[float, float, float, float]

    @classmethod
    def peg(cls, shape: Shape, size_m: float, *, length_m: float = 0.08, rgba=_GREEN):
        """A (green, by default) peg of ``shape`` with diameter/side ``size_m`` [m]."""
        return cls(shape=shape, size_m=size_m, length_m=length_m, rgba=rgba)

    @classmethod
    def hole(cls, shape: Shape, size_m: float, *, depth_m: float = 0.045, rgba=_RED):
        """A (red, by default) hole fixture; ``size_m`` is the hole's diameter/side [m]."""
        return cls(shape=shape, size_m=size_m, length_m=depth_m, rgba=rgba)


class Phase(Section):
    """One phase: its kind, where its relation comes from, and when it ends.

    Exactly one of ``relation`` (a literal DSL string) or ``from_selector: true``
    (the selector writes the relation, the geometric one from ``template``);
    a ``release`` phase may have neither. ``kind`` defaults to ``name`` when
    the name is a phase kind.
    """

    name: str = Field(min_length=1)
    kind: PhaseKind
    relation: str | None = Field(None, description="literal DSL relation")
    from_selector: bool = Field(False, description="the selector writes this phase's relation")
    template: str | None = Field(None, description="relation template the geometric selector fills")
    tolerance_px: float = Field(1.0, gt=0, description="phase ends when ||dy|| < tolerance")
    dwell_s: float = Field(0.3, ge=0)
    timeout_s: float = Field(30.0, gt=0)
    settle_rate_px_s: float | None = Field(
        None,
        ge=0,
        description="inside the tolerance, also wait until |d err/dt| over settle_window_s is "
        "below this [px/s] (None: 0.3 for alignment, off for the other kinds; 0: off)",
    )
    settle_window_s: float = Field(0.6, gt=0, description="window of the settling rate [s]")
    settle_timeout_s: float = Field(
        3.0, gt=0, description="not settled this long after entering the tolerance: end anyway"
    )

    def __init__(self, **data: Any) -> None:
        try:
            super().__init__(**data)
        except ValidationError as exc:
            raise TaskError("Phase(...)", problems_from_validation(exc, Phase)) from None

    @model_validator(mode="before")
    @classmethod
    def _default_kind(cls, data: Any) -> Any:
        if isinstance(data, dict) and "kind" not in data and data.get("name") in PHASE_KINDS:
            data = {**data, "kind": data["name"]}
        return data

    @model_validator(mode="after")
    def _relation_source(self) -> Phase:
        if self.relation is not None and self.from_selector:
            raise ValueError(
                f"phase {self.name!r} has both a literal 'relation' and 'from_selector: true'; "
                "keep one"
            )
        if self.relation is None and not self.from_selector and self.kind != "release":
            raise ValueError(
                f"phase {self.name!r} needs a 'relation' (a literal DSL string) or "
                "'from_selector: true' (only a release phase may have neither)"
            )
        if self.template is not None and not self.from_selector:
            raise ValueError(
                f"phase {self.name!r} has a 'template' but not 'from_selector: true'; the "
                "template is only used by the selector (give 'relation' for a literal one)"
            )
        return self

    # ---- pleasant constructors
    @classmethod
    def literal(cls, name: str, relation: str, *, kind: PhaseKind | None = None, **opts) -> Phase:
        """A phase with a literal relation: ``Phase.literal("insertion", "|u_peg| < 3")``."""
        return cls(name=name, relation=relation, **({"kind": kind} if kind else {}), **opts)

    @classmethod
    def selected(
        cls, name: str, template: str | None = None, *, kind: PhaseKind | None = None, **opts
    ) -> Phase:
        """A phase whose relation the selector writes (the geometric one fills ``template``)."""
        extra = {"kind": kind} if kind else {}
        return cls(name=name, from_selector=True, template=template, **extra, **opts)

    @classmethod
    def release(cls, name: str = "release", **opts) -> Phase:
        """A release phase (opens the gripper; no relation)."""
        return cls(name=name, kind="release", **opts)

    @property
    def source(self) -> Literal["literal", "selector", "none"]:
        """Where the phase's relation comes from."""
        if self.relation is not None:
            return "literal"
        return "selector" if self.from_selector else "none"


class Task(Section):
    """A peg-in-hole task: the objects, named relation parameters, the phases, settings."""

    name: str = Field(min_length=1)
    description: str
    peg: ObjectSpec
    hole: ObjectSpec
    params: dict[str, float] = Field(default_factory=dict)
    phases: list[Phase] = Field(min_length=1)
    perception: PerceptionSettings = PerceptionSettings()
    selector: SelectorSettings = SelectorSettings()
    controller: ControllerSettings = ControllerSettings()
    scene: SceneSettings = SceneSettings()
    hardware: HardwareSettings = HardwareSettings()  # read only by a hardware backend

    def __init__(self, **data: Any) -> None:
        try:
            super().__init__(**data)
        except ValidationError as exc:
            raise TaskError("Task(...)", problems_from_validation(exc, Task)) from None

    @model_validator(mode="after")
    def _check_relations(self) -> Task:
        problems: list[Problem] = []
        try:
            relations.compiler.check_params(self.params)
        except ValueError as exc:
            problems.append(Problem("params", str(exc)))
            raise RelationProblems(problems) from None
        seen: dict[str, int] = {}
        for i, ph in enumerate(self.phases):
            if ph.name in seen:
                problems.append(
                    Problem(
                        f"phases[{i}].name",
                        f"duplicate phase name {ph.name!r} (also phases[{seen[ph.name]}])",
                    )  # fmt: skip
                )
            seen.setdefault(ph.name, i)
            geometric = "geometric" in (self.selector.backend, self.selector.fallback)
            if ph.from_selector and ph.template is None and geometric:
                problems.append(
                    Problem(
                        f"phases[{i}]",
                        f"phase {ph.name!r} has from_selector: true but no 'template'; the "
                        "geometric selector (backend or fallback) writes the relation from it",
                    )
                )
            for key in ("relation", "template"):
                text = getattr(ph, key)
                if text is None:
                    continue
                try:
                    relations.compile(text, self.params)
                except relations.RelationError as exc:
                    problems.append(Problem(f"phases[{i}].{key}", str(exc)))
        if problems:
            raise RelationProblems(problems)
        return self

    # ---- loading and saving
    @classmethod
    def from_dict(cls, data: Any, *, source: str = "<dict>") -> Task:
        """Validate a plain mapping (as loaded from YAML/JSON); :class:`TaskError` if invalid."""
        if not isinstance(data, Mapping):
            raise TaskError(
                source, [Problem("", f"a task must be a mapping, not {type(data).__name__}")]
            )
        return validate_as(cls, dict(data), source=source)

    @classmethod
    def from_yaml_text(cls, text: str, *, source: str = "<string>") -> Task:
        """Parse and validate YAML text; errors name ``source``, the key path and the line."""
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            line = mark.line + 1 if mark is not None else None
            problem = getattr(exc, "problem", None) or str(exc)
            raise TaskError(source, [Problem("", f"not valid YAML: {problem}", line)]) from None
        if data is None:
            raise TaskError(source, [Problem("", "the file is empty")])
        if not isinstance(data, dict):
            raise TaskError(
                source, [Problem("", f"the top level must be a mapping, not {type(data).__name__}")]
            )
        if data.get("mode", "stereo") != "stereo":  # e.g. eye_in_hand: its own schema
            msg = "not a stereo task; load it with qpservo.task.eye_in_hand.EyeInHandTask"
            raise TaskError(source, [Problem("mode", f"mode {data['mode']!r}: {msg}")])
        lines, dupes = yaml_line_index(text)
        if dupes:
            raise TaskError(source, dupes)
        return validate_as(cls, data, source=source, lines=lines)

    @classmethod
    def from_yaml(cls, path: str | Path) -> Task:
        """Load and validate a task file; :class:`TaskError` names the file, key and problem."""
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as exc:
            raise TaskError(
                str(path), [Problem("", f"cannot read the file: {exc.strerror}")]
            ) from None
        except UnicodeDecodeError as exc:
            raise TaskError(str(path), [Problem("", f"not UTF-8 text: {exc.reason}")]) from None
        return cls.from_yaml_text(text, source=str(path))

    def to_dict(self, *, exclude_defaults: bool = False) -> dict[str, Any]:
        """Plain JSON/YAML-ready data; ``Task.from_dict(t.to_dict()) == t``."""
        return self.model_dump(mode="json", exclude_none=True, exclude_defaults=exclude_defaults)

    def to_yaml(self, path: str | Path | None = None, *, exclude_defaults: bool = False) -> str:
        """The task as YAML text (written to ``path`` when given); round-trips via from_yaml."""
        import yaml

        text = yaml.safe_dump(
            self.to_dict(exclude_defaults=exclude_defaults), sort_keys=False, allow_unicode=True
        )
        if path is not None:
            Path(path).write_text(text, encoding="utf-8")
        return text

    def replace(self, **changes: Any) -> Task:
        """A validated copy with ``changes`` (e.g. ``params={...}``, ``phases=[...]``)."""
        return Task.from_dict({**self.model_dump(), **changes}, source=f"Task {self.name!r}")

    # ---- phases and relations
    @property
    def phase_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.phases)

    def phase(self, name: str) -> Phase:
        """The phase called ``name`` (KeyError listing the phases if there is none)."""
        for p in self.phases:
            if p.name == name:
                return p
        raise KeyError(
            f"task {self.name!r} has no phase {name!r}; phases: {list(self.phase_names)}"
        )

    def phase_relation_text(
        self, phase_name: str, selector_relations: Mapping[str, str] | None = None
    ) -> str | None:
        """The relation string of a phase: the literal one, or the selector's.

        ``selector_relations`` maps phase names to the relation strings a
        selector returned. Returns None for a phase without a relation
        (release) and for a ``from_selector`` phase the selector has not
        provided.
        """
        ph = self.phase(phase_name)
        if ph.relation is not None:
            return ph.relation
        if ph.from_selector and selector_relations is not None:
            return selector_relations.get(ph.name)
        return None

    def compile_phase(
        self, phase_name: str, selector_relations: Mapping[str, str] | None = None
    ) -> relations.Compiled | None:
        """:meth:`phase_relation_text` compiled with the task's params (None if no text).

        Raises :class:`relations.RelationError` for a bad selector-provided relation.
        """
        text = self.phase_relation_text(phase_name, selector_relations)
        return None if text is None else relations.compile(text, self.params)

    def compile_template(self, phase_name: str) -> relations.Compiled | None:
        """The phase's template compiled with the task's params (None without a template)."""
        ph = self.phase(phase_name)
        return None if ph.template is None else relations.compile(ph.template, self.params)
