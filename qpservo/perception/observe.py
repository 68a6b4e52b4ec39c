"""One stereo observation: masks, AKAZE candidates and semantic points per view.

``observe(task, images)`` is what every selector starts from (selectors compute it
themselves when not given one), so all backends validate against the same data.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from qpservo.perception.area_edges import area_refined
from qpservo.perception.candidates import object_candidates
from qpservo.perception.segmentation import ObjectMask, segment
from qpservo.perception.semantic import (
    HolePlane,
    SemanticError,
    hole_plane,
    hole_points,
    peg_points,
)
from relations.names import VIEWS


@dataclass(frozen=True)
class ViewObservation:
    """One view. masks: {'peg','hole'} -> ObjectMask; candidates: -> (K, 2) [px];
    semantic: -> {name: (2,)} (empty when it could not be measured, see ``errors``)."""

    view: str
    image_size: tuple[int, int]  # (width, height) [px]
    masks: dict[str, ObjectMask]
    candidates: dict[str, np.ndarray]
    semantic: dict[str, dict[str, np.ndarray]]
    errors: dict[str, str] = field(default_factory=dict)
    plane: HolePlane | None = None  # the hole's top plane (semantic.hole_plane)


@dataclass(frozen=True)
class Observation:
    views: MappingProxyType  # view -> ViewObservation

    def __getitem__(self, view: str) -> ViewObservation:
        return self.views[view]


def check_images(images: Any) -> dict[str, np.ndarray]:
    """Validate {'left': (H, W, 3) uint8, 'right': ...} (also accepts a (left, right) pair)."""
    if isinstance(images, (tuple, list)) and len(images) == 2:
        images = dict(zip(VIEWS, images, strict=True))
    if not isinstance(images, dict) or set(images) != set(VIEWS):
        got = sorted(images) if isinstance(images, dict) else type(images).__name__
        raise ValueError(f"images: expected a dict with keys 'left' and 'right', got {got}")
    for v, im in images.items():
        if not isinstance(im, np.ndarray) or im.ndim != 3 or im.shape[2] != 3:
            raise ValueError(
                f"images[{v!r}]: expected (H, W, 3) uint8, got {getattr(im, 'shape', im)}"
            )
        if im.dtype != np.uint8:
            raise ValueError(f"images[{v!r}]: expected dtype uint8, got {im.dtype}")
    if images["left"].shape != images["right"].shape:
        raise ValueError(
            f"images: left {images['left'].shape} and right {images['right'].shape} differ in size"
        )
    return images


def observe_view(task: Any, image: np.ndarray, view: str) -> ViewObservation:
    """Segment, detect candidates and measure semantic points in one view."""
    settings = task.perception
    masks = segment(image, settings, view=view)
    cands = {n: object_candidates(image, masks[n].mask, settings) for n in masks}
    sem: dict[str, dict[str, np.ndarray]] = {"peg": {}, "hole": {}}
    errors: dict[str, str] = {}
    plane = None
    try:
        if not masks["hole"].inner:
            raise SemanticError("hole fixture mask has no inner contour")
        hole_pl = hole_plane(
            area_refined(masks["hole"].inner[0], image),
            task.hole.shape,
            outer=masks["hole"].outer,
            occluder=masks["peg"].mask,
        )
        sem["hole"] = hole_points(
            masks["hole"].inner,
            task.hole.shape,
            occluder=masks["peg"].mask,
            mask=masks["hole"].mask,
            occlusion_margin_px=settings.occlusion_margin_px,
            horizon=hole_pl.horizon,
            image=image,
        )
        plane = hole_pl  # (an occluded opening's rim does not give the plane)
    except (SemanticError, np.linalg.LinAlgError) as exc:
        errors["hole"] = str(exc)
    try:
        sem["peg"] = peg_points(
            masks["peg"].outer,
            task.peg.shape,
            plane=plane,
            image_size=(image.shape[1], image.shape[0]),
            learned_mask=settings.segmenter != "hsv",
        )
    except (SemanticError, np.linalg.LinAlgError) as exc:
        errors["peg"] = str(exc)
    h, w = image.shape[:2]
    return ViewObservation(view, (w, h), masks, cands, sem, errors, plane)


def observe(task: Any, images: Any) -> Observation:
    """Both views -> Observation (raises SegmentationError when an object is missing)."""
    images = check_images(images)
    return Observation(MappingProxyType({v: observe_view(task, images[v], v) for v in VIEWS}))
