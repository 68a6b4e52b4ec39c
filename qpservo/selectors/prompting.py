"""The LLM selector's prompts: templates from ``prompts/`` filled with the observation.

* object prompt (per object and view): the AKAZE candidates, as ``u=.., v=..`` text
  (the paper's listing) or, with images, numbered (``#k: u=.., v=..``) and drawn on
  the view;
* relation prompt: per view, the numbered points the model chooses the tracked ones
  from (its feature points and the points measured on the outlines, in image order,
  unnamed) and the task's semantic description of the two points; never the answer.

A message's content is text, or with images ``[text part, image_url part, ...]``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from string import Template
from typing import Any

import numpy as np

from qpservo.perception.candidates import format_candidates
from qpservo.perception.observe import Observation
from qpservo.perception.semantic import DESCRIPTIONS
from qpservo.selectors.base import CHOSEN, OBJECTS, VIEWS, SelectionError
from qpservo.selectors.vision import annotated_view, image_part

PROMPTS_DIR = Path(__file__).resolve().parents[2] / "prompts"
OBJECT_DESC = {
    "peg": "the green {shape} peg held by the gripper",
    "hole": "the red {shape} hole fixture on the table",
}
UV = tuple[float, float]


def load_prompt(name: str, prompts_dir: str | Path | None = None) -> Template:
    path = Path(prompts_dir or PROMPTS_DIR) / f"{name}.txt"
    try:
        return Template(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SelectionError(
            f"prompt template {path} not found (selector.prompts_dir points elsewhere?)"
        ) from None


def numbered_candidates(points: np.ndarray) -> str:
    """'#1: u=.., v=..; #2: ...' (1-based numbers)."""
    pts = np.asarray(points, float).reshape(-1, 2)
    return "; ".join(f"#{i + 1}: u={u:.2f}, v={v:.2f}" for i, (u, v) in enumerate(pts))


def _content(text: str, pictures: list[np.ndarray]) -> str | list[dict[str, Any]]:
    if not pictures:
        return text
    return [{"type": "text", "text": text}, *(image_part(p) for p in pictures)]


def object_message(
    task: Any, obs: Observation, obj: str, view: str, *, images=None, max_px: int = 512
) -> dict[str, Any]:
    """The user message asking for ``obj``'s feature and core points in ``view``.
    With ``images`` ({view: (H, W, 3) uint8}) the candidates are numbered and drawn."""
    st = task.selector
    vo = obs[view]
    w, h = vo.image_size
    cands = vo.candidates[obj]
    vision = images is not None
    text = load_prompt("object", st.prompts_dir).substitute(
        view=view,
        width=w,
        height=h,
        task=task.description,
        object=obj,
        object_desc=OBJECT_DESC[obj].format(shape=getattr(task, obj).shape),
        candidates=numbered_candidates(cands) if vision else format_candidates(cands),
        point_rule="give its number, or copy its u, v" if vision else "copy its u, v",
        point_form="number" if vision else "(u, v)",
        image_note=(
            f"\nThe image shows this view (around the {obj}) with the {obj}'s candidate points "
            "drawn and numbered."
            if vision
            else ""
        ),
    )
    pics = []
    if vision:
        pts = [(i + 1, obj, (float(u), float(v))) for i, (u, v) in enumerate(cands)]
        pics.append(annotated_view(images[view], pts, max_side_px=max_px, crop=st.image_crop))
    return {"role": "user", "content": _content(text, pics)}


@dataclass(frozen=True)
class Listed:
    """A numbered point of the relation prompt: number (1-based, per view), object,
    (u, v) [px] and what it is to the model (its own feature name, or an outline point)."""

    number: int
    obj: str
    uv: UV
    label: str


def relation_listing(
    obs: Observation, features: Mapping[str, Mapping[str, Mapping[str, UV]]]
) -> dict[str, list[Listed]]:
    """{view: [Listed]}: per object its feature points and its measured outline points
    (deduplicated within 1 px), sorted by (v, u), numbered peg first, then hole."""
    out: dict[str, list[Listed]] = {}
    for view in VIEWS:
        rows: list[Listed] = []
        for obj in OBJECTS:
            pts: list[tuple[UV, str]] = [
                ((float(u), float(v)), f'{obj}, feature "{name}"')
                for name, (u, v) in features[obj][view].items()
            ]
            for q in obs[view].semantic[obj].values():
                uv = (float(q[0]), float(q[1]))
                if all(np.hypot(uv[0] - p[0], uv[1] - p[1]) > 1.0 for p, _ in pts):
                    pts.append((uv, f"{obj}, point on the outline"))
            for uv, label in sorted(pts, key=lambda t: (t[0][1], t[0][0])):
                rows.append(Listed(len(rows) + 1, obj, uv, label))
        out[view] = rows
    return out


def relation_message(
    task: Any,
    obs: Observation,
    listing: Mapping[str, list[Listed]],
    phases: list[Any],
    *,
    images=None,
    max_px: int = 512,
) -> dict[str, Any]:
    """The user message asking for the tracked points (by number) and the relations."""
    st = task.selector
    w, h = obs["left"].image_size
    lines = []
    for view in VIEWS:
        lines.append(f"{view} view:")
        lines += [
            f"  #{r.number} (u={r.uv[0]:.2f}, v={r.uv[1]:.2f}) {r.label}" for r in listing[view]
        ]
    params_text = ", ".join(f"{k} = {v:g}" for k, v in task.params.items()) or "none"
    text = load_prompt("relation", st.prompts_dir).substitute(
        width=w,
        height=h,
        task=task.description,
        params=params_text,
        peg_point=DESCRIPTIONS[CHOSEN["peg"]],
        hole_point=DESCRIPTIONS[CHOSEN["hole"]],
        points="\n".join(lines),
        phase_lines=",\n    ".join(f'"{p.name}": "relation"' for p in phases),
        image_note=(
            "\nThe two images (left view, then right view, each around the objects) show "
            "these points drawn and numbered (peg points yellow, hole points blue)."
            if images is not None
            else ""
        ),
    )
    pics = []
    if images is not None:
        for view in VIEWS:
            pts = [(r.number, r.obj, r.uv) for r in listing[view]]
            pics.append(annotated_view(images[view], pts, max_side_px=max_px, crop=st.image_crop))
    return {"role": "user", "content": _content(text, pics)}
