"""The offline geometric selector (default): the paper's criteria, computed.

Per object and view, each AKAZE candidate is scored with the three terms of the
paper's eq. (6):

* symmetry: its mirror image across the object's axis has a candidate nearby;
* stability: it sits on the object's geometric structure (a silhouette corner or a
  rim extreme, i.e. near a semantic point) rather than on surface texture;
* proximity: it is close to the inner edge (the hole's rim; the peg's bottom edge,
  the part that enters the hole).

The 8 best become the feature points; the 4 core points are the candidates nearest
four semantic points (the semantic point itself when no candidate is near); the
chosen point is the semantic point (peg bottom-face centre, hole top-opening centre)
with the candidates that support it. Relations are the task's phase templates.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from qpservo.perception.observe import Observation, ViewObservation, observe
from qpservo.selectors.base import (
    CHOSEN,
    MAX_FEATURES,
    OBJECTS,
    VIEWS,
    ChosenPoint,
    ObjectSelection,
    Selection,
    SelectionError,
    selector_phases,
)

CORE_ROLES = {
    "peg": ("peg_bottom_left", "peg_bottom_right", "peg_lowest", "peg_bottom_center"),
    "hole": ("hole_far_rim", "hole_near_rim", "hole_left_rim", "hole_right_rim"),
}
SUPPORT_ROLES = {
    "peg": ("peg_bottom_left", "peg_bottom_right", "peg_lowest"),
    "hole": ("hole_far_rim", "hole_near_rim", "hole_left_rim", "hole_right_rim"),
}
SUPPORT_PX = 8.0


def template_relations(task: Any) -> dict[str, str]:
    """{phase name: template} for the selector's phases; a phase without one is an error."""
    out = {}
    for p in selector_phases(task):
        if not p.template:
            raise SelectionError(
                f"phase {p.name!r} has from_selector: true but no template; the geometric "
                "selector writes relations from templates (add `template:` to the task file)"
            )
        out[p.name] = p.template
    return out


def _axis(vo: ViewObservation) -> tuple[np.ndarray, np.ndarray]:
    """Axis (point, unit direction) of the peg in this view, reused for the hole."""
    sem = vo.semantic["peg"]
    if "peg_axis_top" in sem and "peg_bottom_center" in sem:
        d = sem["peg_bottom_center"] - sem["peg_axis_top"]
        n = np.linalg.norm(d)
        if n > 1e-6:
            return sem["peg_bottom_center"], d / n
    return np.zeros(2), np.array([0.0, 1.0])


def _edge_points(vo: ViewObservation, obj: str) -> np.ndarray:
    """The 'inner edge' of an object: hole rim, or the lower half of the peg outline."""
    m = vo.masks[obj]
    if obj == "hole":
        return m.inner[0] if m.inner else m.outer
    out = m.outer
    return out[out[:, 1] >= np.median(out[:, 1])]


def score_candidates(vo: ViewObservation, obj: str) -> np.ndarray:
    """Paper eq. (6) per candidate: w_sym + w_stab + w_prox, shape (K,)."""
    c = vo.candidates[obj]
    if len(c) == 0:
        return np.zeros(0)
    sem = vo.semantic[obj]
    if obj == "peg":
        p0, d = _axis(vo)
    else:
        _, d = _axis(vo)
        p0 = sem.get("hole_top_center", vo.masks["hole"].centroid)
    n = np.array([-d[1], d[0]])
    mirror = c - 2 * ((c - p0) @ n)[:, None] * n
    dm = np.linalg.norm(mirror[:, None, :] - c[None, :, :], axis=2)
    np.fill_diagonal(dm, np.inf)
    w_sym = np.exp(-0.5 * (dm.min(axis=1) / 3.0) ** 2)
    if sem:
        sp = np.array(list(sem.values()))
        ds = np.linalg.norm(c[:, None, :] - sp[None], axis=2).min(axis=1)
        w_stab = np.exp(-ds / 10.0)
    else:
        w_stab = np.zeros(len(c))
    edge = _edge_points(vo, obj)
    de = np.linalg.norm(c[:, None, :] - edge[None], axis=2).min(axis=1)
    w_prox = np.exp(-de / 8.0)
    return w_sym + w_stab + w_prox


def _name_point(
    p: np.ndarray, sem: Mapping[str, np.ndarray], obj: str, used: set[str], axis=None
) -> str:
    """The nearest semantic point's name, or a name from the position about the axis
    (e.g. ``peg_left_upper``, ``hole_right_lower``), made unique."""
    best, dist = None, np.inf
    for k, q in sem.items():
        d = float(np.hypot(*(p - q)))
        if d < dist:
            best, dist = k, d
    if best is not None and dist <= SUPPORT_PX:
        base = best
    elif axis is not None:
        p0, d = axis
        n = np.array([-d[1], d[0]])
        t = float((p - p0) @ n)
        side = "axis" if abs(t) < 3.0 else ("right" if t * n[0] > 0 else "left")
        level = "upper" if float((p - p0) @ d) < 0 else "lower"
        base = f"{obj}_{side}_{level}"
    else:
        base = f"{obj}_point"
    name, i = base, 2
    while name in used:
        name, i = f"{base}_{i}", i + 1
    used.add(name)
    return name


def select_object(vo: ViewObservation, obj: str) -> ObjectSelection:
    """Features, core points and the chosen point of one object in one view."""
    sem = vo.semantic[obj]
    target = CHOSEN[obj]
    if target not in sem:
        why = vo.errors.get(obj, "not measured")
        raise SelectionError(f"{obj} in the {vo.view} view: cannot measure {target}: {why}")
    cands = vo.candidates[obj]
    used: set[str] = set()
    features: dict[str, tuple[float, float]] = {}
    if len(cands):
        order = np.argsort(-score_candidates(vo, obj), kind="stable")[:MAX_FEATURES]
        p0, d = _axis(vo)
        if obj == "hole":
            p0 = sem[target]
        for i in sorted(order, key=lambda i: (cands[i][1], cands[i][0])):
            p = cands[i]
            name = _name_point(p, sem, obj, used, (p0, d))
            features[name] = (float(p[0]), float(p[1]))
    else:
        features[target] = (float(sem[target][0]), float(sem[target][1]))
    core: dict[str, tuple[float, float]] = {}
    for role in CORE_ROLES[obj]:
        q = sem.get(role, sem[target])
        if len(cands):
            j = int(np.argmin(np.linalg.norm(cands - q, axis=1)))
            if np.hypot(*(cands[j] - q)) <= SUPPORT_PX:
                q = cands[j]
        core[role] = (float(q[0]), float(q[1]))
    support: list[tuple[float, float]] = []
    for role in SUPPORT_ROLES[obj]:
        if role in sem and len(cands):
            d = np.linalg.norm(cands - sem[role], axis=1)
            for j in map(int, np.nonzero(d <= SUPPORT_PX)[0]):
                p = (float(cands[j][0]), float(cands[j][1]))
                if p not in support:
                    support.append(p)
    chosen = ChosenPoint(
        semantic=target,
        label=target,
        uv=(float(sem[target][0]), float(sem[target][1])),
        support=tuple(support),
    )
    return ObjectSelection(features, core, chosen)


class GeometricSelector:
    """Offline selector: deterministic, needs no network (``seed`` is unused)."""

    name = "geometric"

    def select(
        self,
        task: Any,
        images: Mapping[str, np.ndarray] | None,
        *,
        seed: int = 0,
        observation: Observation | None = None,
        notes: tuple[str, ...] = (),
        requested: str | None = None,
        fallback: tuple[str, ...] = (),
    ) -> Selection:
        obs = observation if observation is not None else observe(task, images)
        per = {o: {v: select_object(obs[v], o) for v in VIEWS} for o in OBJECTS}
        return Selection(
            peg=per["peg"],
            hole=per["hole"],
            relations=template_relations(task),
            image_size=obs["left"].image_size,
            params=task.params,
            backend=self.name,
            notes=notes,
            requested=requested,
            fallback=fallback,
        )
