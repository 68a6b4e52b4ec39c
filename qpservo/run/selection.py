"""What the loop takes from a selection: each phase's compiled relations and the report's
record of the selection (with the relation text each phase ran)."""

from __future__ import annotations

from typing import Any


def compiled_relations(task: Any, sel: Any) -> dict[str, Any]:
    """Each phase's compiled relation set: a literal relation of the task file wins over the
    selector's (``Task.phase_relation_text``); the selector's arrive compiled already."""
    rel = dict(sel.relations)
    return {
        ph.name: sel.compiled[ph.name]
        if ph.relation is None and ph.name in sel.compiled
        else task.compile_phase(ph.name, rel)
        for ph in task.phases
    }


def selector_report(task: Any, sel: Any) -> dict[str, Any]:
    """The selection as the report keeps it, with the relation text each phase used."""
    rel = dict(sel.relations)
    used = {ph.name: task.phase_relation_text(ph.name, rel) for ph in task.phases}
    return {**sel.to_dict(), "relations_used": used}
