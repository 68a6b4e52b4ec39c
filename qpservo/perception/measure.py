"""An object's semantic point measured from one frame: segmentation (classical or the
learned masks), the semantic fit (``qpservo.perception.semantic``), within a region of
interest around a predicted point when one is given. No tracking state: the tracker
(``qpservo.perception.tracking``) calls it every frame (reanchor) or on re-acquisition."""

from __future__ import annotations

from typing import Any

import numpy as np

from qpservo.perception.area_edges import area_rim
from qpservo.perception.segmentation import (
    SegmentationError,
    object_mask,
    segment_object,
)
from qpservo.perception.semantic import (
    HolePlane,
    SemanticError,
    hole_plane,
    hole_points,
    peg_geometry,
)


def _roi(center: np.ndarray, shape: tuple[int, int], half: int) -> tuple[int, int, int, int]:
    h, w = shape[:2]
    u, v = int(round(center[0])), int(round(center[1]))
    return max(0, u - half), max(0, v - half), min(w, u + half), min(h, v + half)


def _check_peg_bottom_visible(outer: np.ndarray, rim: np.ndarray | None) -> None:
    """Raise SemanticError when the fixture hides the peg's bottom (peg in the hole): the
    peg's lower outline then runs along the *near* half of the opening's rim (the static
    ``rim`` contour (M, 2) measured before the peg got there). A peg hovering above the
    hole is seen higher up, over the opening's centre or far rim, and is not affected."""
    if rim is None or len(rim) < 3:
        return
    near = rim[rim[:, 1] > rim[:, 1].mean()]
    low = outer[outer[:, 1] > outer[:, 1].max() - 0.25 * np.ptp(outer[:, 1])]
    if len(near) == 0 or len(low) == 0:
        return
    d = np.linalg.norm(low[:, None, :] - near[None, :, :], axis=2).min(axis=1)
    frac = float(np.mean(d < 1.5))
    if frac > 0.4:
        raise SemanticError(
            f"the peg's bottom edge is hidden by the fixture ({100 * frac:.0f}% of it runs "
            "along the near rim of the hole): the peg is in the hole"
        )


def measure_semantic(
    image: np.ndarray,
    obj: str,
    task: Any,
    *,
    near: np.ndarray | None = None,
    roi_half_px: int | None = None,
    plane: HolePlane | None = None,
    rim: np.ndarray | None = None,
    memo: dict | None = None,
    raw: dict | None = None,
) -> np.ndarray:
    """The object's semantic point in one image, (2,) [px] (SegmentationError/SemanticError).

    With ``near`` and ``roi_half_px`` only a window around ``near`` is segmented (faster;
    the window must contain the whole object). ``memo``: a dict the caller keeps per view
    and object between frames; the peg's bottom-face fit starts from the last one there.
    ``raw``: the learned segmenter's masks of the whole image (``learned_masks``), cropped
    to the window; None: the HSV thresholds."""
    st = task.perception
    x0 = y0 = 0
    img = image
    if near is not None and roi_half_px:
        x0, y0, x1, y1 = _roi(near, image.shape, roi_half_px)
        img = np.ascontiguousarray(image[y0:y1, x0:x1])
    rw = raw or {}
    if img is not image:
        rw = {n: np.ascontiguousarray(m[y0:y1, x0:x1]) for n, m in rw.items()}
    off = np.array([x0, y0], float)
    if obj == "peg":
        m = segment_object(img, "peg", st, raw=rw.get("peg"))
        if m.mask[0].any() or m.mask[-1].any() or m.mask[:, 0].any() or m.mask[:, -1].any():
            if img is not image:  # touches the window: measure on the full image
                return measure_semantic(image, obj, task, plane=plane, rim=rim, memo=memo, raw=raw)
        size = (image.shape[1], image.shape[0])
        _check_peg_bottom_visible(m.outer + off, rim)
        hint = memo.get("face") if memo is not None else None
        geo = peg_geometry(
            m.outer + off,
            task.peg.shape,
            plane=plane,
            image_size=size,
            face_hint=hint,
            learned_mask=rw.get("peg") is not None,
        )
        if memo is not None:
            memo["face"] = geo.face
        return geo.points["peg_bottom_center"]
    horizon = None if plane is None else _shifted_line(plane.horizon, off)
    return _hole_center(img, task, raw=rw, horizon=horizon) + off


def _hole_center(img: np.ndarray, task: Any, *, raw: dict, horizon: np.ndarray | None):
    """The hole's top centre (2,) [px] in the window ``img`` (``raw``: the learned masks
    cropped to it, ``horizon``: in its coordinates); raises like ``measure_semantic``."""
    st = task.perception
    try:
        peg = object_mask(img, "peg", st, raw=raw.get("peg"))
    except SegmentationError:
        peg = None
    # the fixture's mask and rim; its outer outline is not read here, nor its rim when the
    # peg is in the window (``hole_points`` then takes the rim from the mask and the peg's)
    occluded = peg is not None and bool(peg.any())
    m = segment_object(
        img, "hole", st, raw=raw.get("hole"), refine_outer=False, refine_inner=not occluded
    )
    pts = hole_points(
        m.inner,
        task.hole.shape,
        occluder=peg,
        mask=m.mask,
        occlusion_margin_px=st.occlusion_margin_px,
        horizon=horizon,
        image=img,
    )
    return pts["hole_top_center"]


def _shifted_line(line: np.ndarray | None, off: np.ndarray) -> np.ndarray | None:
    """A line (3,) of image coordinates in the coordinates of a window at ``off`` (2,)."""
    if line is None:
        return None
    return np.array([line[0], line[1], line[2] + line[:2] @ off])


def start_plane(
    task: Any,
    image: np.ndarray,
    rim: np.ndarray | None,
    outer: np.ndarray | None,
    *,
    raw: dict | None = None,
    mask: np.ndarray | None = None,
) -> HolePlane | None:
    """The hole's plane in one view from the start frame's fixture rim and outer contour
    (the peg masked out of the outer edge), or None when it cannot be measured. ``raw``:
    as ``measure_semantic``'s. ``mask``: the fixture's (H, W) bool mask; the opening's
    homography (a round one's ellipse and horizon) is then fitted to its rim measured by
    area along the pixel grid (``area_edges.area_rim``: the lining's grey band at the rim
    does not move it), not to ``rim``."""
    if rim is None:
        return None
    if mask is not None:
        by_area = area_rim(mask, image)
        rim = rim if by_area is None else by_area
    try:
        peg = object_mask(image, "peg", task.perception, raw=(raw or {}).get("peg"))
    except SegmentationError:
        peg = None
    try:
        return hole_plane(rim, task.hole.shape, outer=outer, occluder=peg)
    except SemanticError:
        return None
