"""The geometric reasoner's check of a model's answer (nothing is taken on trust).

* feature/core points must be listed candidates (snapped within ``snap_px``, else
  refused), or the numbers of listed candidates;
* the chosen point of each object and view must be the object's semantic point
  (``peg_bottom_center`` / ``hole_top_center``, measured from the outline): a pick
  farther than ``semantic_snap_px`` from it is refused with what the pick is instead;
* each relation must compile in the DSL and be satisfiable near the measured hole.

Every refusal is a :class:`~qpservo.selectors.reply.ReplyError` whose message is sent
back to the model; none of them gives the model the answer's coordinates.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

import relations
from qpservo.perception.observe import Observation, ViewObservation
from qpservo.perception.semantic import DESCRIPTIONS
from qpservo.selectors.base import CHOSEN, MAX_FEATURES, N_CORE, ChosenPoint
from qpservo.selectors.geometric import SUPPORT_ROLES
from qpservo.selectors.reply import Point, ReplyError
from qpservo.task.regions import lp_status

UV = tuple[float, float]


def resolve_number(n: int, listed: Sequence[UV] | np.ndarray, where: str) -> UV:
    """Point number ``n`` (1-based) of a listing, or ReplyError."""
    if not 1 <= n <= len(listed):
        raise ReplyError(f"{where}: there is no point #{n} (the list has 1 to {len(listed)})")
    u, v = listed[n - 1]
    return float(u), float(v)


def snap_to_candidates(
    points: Mapping[str, Point],
    cands: np.ndarray,
    snap_px: float,
    where: str,
    *,
    numbered: bool = False,
) -> dict[str, UV]:
    """Each named point -> the nearest candidate within ``snap_px``, else ReplyError.
    With ``numbered`` an int is the candidate's 1-based number in the listing."""
    out = {}
    for name, p in points.items():
        if len(cands) == 0:
            raise ReplyError(f"{where}: there are no candidates to choose from")
        if isinstance(p, int):
            if not numbered:
                raise ReplyError(f"{where}: give point {name!r} as (u, v) copied from the list")
            out[str(name)[:64]] = resolve_number(p, cands, f"{where} {name!r}")
            continue
        d = np.linalg.norm(cands - np.asarray(p), axis=1)
        j = int(np.argmin(d))
        if d[j] > snap_px:
            raise ReplyError(
                f"{where}: point {name!r} ({p[0]:.1f}, {p[1]:.1f}) is not one of the listed "
                f"candidates (nearest is {d[j]:.1f} px away); copy points from the list"
            )
        out[str(name)[:64]] = (float(cands[j][0]), float(cands[j][1]))
    return out


def validate_object(
    vo: ViewObservation, obj: str, feats: dict, core: dict, *, snap_px: float, numbered=False
) -> tuple[dict, dict]:
    where = f"{obj} ({vo.view} view)"
    if not 1 <= len(feats) <= MAX_FEATURES:
        raise ReplyError(f"{where}: give 1 to {MAX_FEATURES} feature points, got {len(feats)}")
    if len(core) != N_CORE:
        raise ReplyError(f"{where}: give exactly {N_CORE} core points, got {len(core)}")
    cands = vo.candidates[obj]
    kw = dict(numbered=numbered)
    return (
        snap_to_candidates(feats, cands, snap_px, f"{where} feature points", **kw),
        snap_to_candidates(core, cands, snap_px, f"{where} core points", **kw),
    )


def _what_it_is(vo: ViewObservation, p: np.ndarray, snap_px: float) -> str:
    """'; it is the <description>' of the semantic point nearest to p (any object)."""
    best = (np.inf, "")
    for obj in ("peg", "hole"):
        for k, r in vo.semantic[obj].items():
            best = min(best, (float(np.hypot(*(p - r))), k))
    if best[0] <= snap_px:
        return f"; it is the {DESCRIPTIONS.get(best[1], best[1])}"
    return ""


def validate_chosen(
    vo: ViewObservation,
    obj: str,
    name: str,
    p: Point,
    *,
    snap_px: float,
    listed: Sequence[tuple[str, UV]] = (),
) -> ChosenPoint:
    """The pick (a point (u, v), or the number of a point in ``listed`` = [(object,
    (u, v))] of this view) must be the object's semantic point within ``snap_px``."""
    target = CHOSEN[obj]
    sem = vo.semantic[obj]
    where = f"{obj} point in the {vo.view} view"
    if target not in sem:
        raise ReplyError(
            f"{where}: the {DESCRIPTIONS[target]} cannot be measured in this view "
            f"({vo.errors.get(obj, 'not visible')})"
        )
    label = f"{name!r}"
    if isinstance(p, int):
        if not 1 <= p <= len(listed):
            raise ReplyError(f"{where}: there is no point #{p} in the {vo.view} view's list")
        label = f"{name!r} (#{p})"
        owner, p = listed[p - 1]
        if owner != obj:
            raise ReplyError(f"{where}: {label} is a {owner} point; pick one of the {obj}'s")
    h, w = vo.masks[obj].mask.shape
    if not (0 <= p[0] < w and 0 <= p[1] < h):
        raise ReplyError(f"{where}: ({p[0]:.1f}, {p[1]:.1f}) is outside the {w}x{h} image")
    q = sem[target]
    d = float(np.hypot(*(np.asarray(p) - q)))
    if d > snap_px:
        raise ReplyError(
            f"{where}: {label} at ({p[0]:.1f}, {p[1]:.1f}) is {d:.1f} px from the "
            f"{DESCRIPTIONS[target]}{_what_it_is(vo, np.asarray(p), snap_px)}; the tracked "
            f"{obj} point must be the {DESCRIPTIONS[target]}: where peg and hole coincide "
            "after insertion"
        )
    cands = vo.candidates[obj]
    support = []
    for role in SUPPORT_ROLES[obj]:
        if role in sem and len(cands):
            dd = np.linalg.norm(cands - sem[role], axis=1)
            support += [(float(c[0]), float(c[1])) for c in cands[dd <= 8.0]]
    return ChosenPoint(
        semantic=target,
        label=str(name)[:64],
        uv=(float(q[0]), float(q[1])),
        support=tuple(dict.fromkeys(support)),
    )


def check_relation(text: str, phase: Any, obs: Observation, params: Mapping[str, float]):
    """Compile a relation and check it can hold with the hole where it is (LP)."""
    try:
        comp = relations.compile(text, params=params)
    except relations.RelationError as exc:
        raise ReplyError(f"relation for phase {phase.name!r} rejected by the DSL: {exc}") from None
    if phase.kind == "alignment" and comp.n_eq == 0:
        raise ReplyError(
            f"relation for phase {phase.name!r} must fix the target with equalities "
            "(e.g. u_peg = u_hole and v_peg = v_hole - hover)"
        )
    w, h = obs["left"].image_size
    bounds: list[tuple[float, float]] = []
    for col in comp.columns:
        q, v = col.rsplit("_", 1)
        view = "left" if v == "l" else "right"
        if q.endswith("hole"):
            x = obs[view].semantic["hole"].get("hole_top_center")
            if x is None:
                bounds.append((0, w if q.startswith("u") else h))
                continue
            val = float(x[0] if q.startswith("u") else x[1])
            bounds.append((val, val))
        else:
            bounds.append((0, w if q.startswith("u") else h))
    status = lp_status(comp, bounds, margin_px=1.0)
    if status != 0:
        raise ReplyError(
            f"relation for phase {phase.name!r} ({text!r}) cannot hold anywhere in the "
            "images with the hole where it is; write a satisfiable relation"
        )
    return comp
