"""Relations whose region is empty inside the image: caught before anything moves.

A relation compiles to ``A s <= b`` (and ``Aeq s = beq``) over the 8 image coordinates of
the peg and hole points. If no placement of both points *inside the images* satisfies it
(``v_peg < v_hole - 5000`` in a 480-px image), no motion can: the loop would only find out
when the QP stays infeasible. :func:`empty_regions` solves the linear feasibility problem
(an LP, the check the LLM selector applies with the measured hole) with every coordinate
free within its image, for every phase's literal relation and template.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class EmptyRegion:
    phase: str
    text: str

    def message(self, image_size: tuple[int, int]) -> str:
        w, h = image_size
        return (
            f"phase {self.phase!r}: relation {' '.join(self.text.split())!r} cannot hold "
            f"anywhere in a {w}x{h} image; widen it (or fix its parameters)"
        )


def lp_status(compiled, bounds, *, margin_px: float = 0.0) -> int:
    """scipy's ``linprog`` status of finding a point of ``compiled``'s region within the
    per-column ``bounds`` (inequalities strict by ``margin_px``): 0 found, 2 infeasible."""
    from scipy.optimize import linprog

    res = linprog(
        np.zeros(len(bounds)),
        A_ub=compiled.A if compiled.n_ineq else None,
        b_ub=(compiled.b - margin_px) if compiled.n_ineq else None,
        A_eq=compiled.Aeq if compiled.n_eq else None,
        b_eq=compiled.beq if compiled.n_eq else None,
        bounds=bounds,
        method="highs",
    )
    return int(res.status)


def region_is_empty(compiled, image_size: tuple[int, int], *, margin_px: float = 0.0) -> bool:
    """True if no peg/hole points inside the image satisfy ``compiled`` (strictly by
    ``margin_px`` for the inequalities)."""
    w, h = image_size
    bounds = [(0.0, float(w if c.split("_")[0] == "u" else h)) for c in compiled.columns]
    return lp_status(compiled, bounds, margin_px=margin_px) == 2  # infeasible


def empty_regions(task, image_size: tuple[int, int] | None = None) -> list[EmptyRegion]:
    """The phases of ``task`` whose literal relation or template has an empty region
    (``image_size`` (w, h) [px], default the task's camera)."""
    size = image_size or (task.scene.camera.width, task.scene.camera.height)
    out = []
    for ph in task.phases:
        for text, compiled in (
            (ph.relation, task.compile_phase(ph.name) if ph.relation is not None else None),
            (ph.template, task.compile_template(ph.name)),
        ):
            if compiled is not None and region_is_empty(compiled, size):
                out.append(EmptyRegion(ph.name, text))
    return out
