"""Colour segmentation of the peg (green) and the hole fixture (red).

HSV thresholding with the task file's ranges (several bands per object, e.g. the
two red bands around the hue wrap-around), a morphological opening and closing,
then the largest connected component per object. Holes *inside* the component
are kept: the red fixture's inner contour is the hole's top rim.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import cv2
import numpy as np

from qpservo.errors import QPServoError
from qpservo.perception.subpixel import object_edges, outward_normals
from qpservo.settings import PerceptionSettings

OBJECTS = ("peg", "hole")


class SegmentationError(QPServoError, ValueError):
    """An object was not found in an image (what, which view, what to check)."""


@dataclass(frozen=True)
class ObjectMask:
    """One object's segmentation in one view.

    mask: (H, W) bool, the largest component with its interior holes kept.
    outer: (N, 2) float64 outer contour (u, v) [px].
    inner: list of (M, 2) float64 inner contours (holes of the component), largest first.
    area_px: pixel count of ``mask``.
    """

    name: str
    mask: np.ndarray
    outer: np.ndarray
    inner: list[np.ndarray] = field(default_factory=list)
    area_px: int = 0

    @property
    def centroid(self) -> np.ndarray:
        """Centroid (u, v) of the mask pixels, shape (2,) [px]."""
        vs, us = np.nonzero(self.mask)
        return np.array([us.mean(), vs.mean()])


def _check_image(image: np.ndarray, where: str) -> None:
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3:
        shape = getattr(image, "shape", type(image).__name__)
        raise ValueError(f"{where}: expected an (H, W, 3) uint8 RGB image, got {shape}")
    if image.dtype != np.uint8:
        raise ValueError(f"{where}: expected dtype uint8, got {image.dtype}")


def hsv_mask(image: np.ndarray, ranges: list) -> np.ndarray:
    """Raw threshold: union of the HSV bands. image (H, W, 3) uint8 RGB -> (H, W) uint8 {0, 255}."""
    _check_image(image, "hsv_mask")
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)
    out = np.zeros(image.shape[:2], np.uint8)
    for lo, hi in ranges:
        np.bitwise_or(
            out, cv2.inRange(hsv, np.array(lo, np.uint8), np.array(hi, np.uint8)), out=out
        )
    return out


def clean_mask(raw: np.ndarray, *, kernel_px: int = 3) -> np.ndarray:
    """Opening (removes speckle) then closing (fills pinholes) with a square kernel."""
    if kernel_px <= 1:
        return raw
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (kernel_px, kernel_px))
    out = cv2.morphologyEx(raw, cv2.MORPH_OPEN, k)
    return cv2.morphologyEx(out, cv2.MORPH_CLOSE, k)


def largest_component(binary: np.ndarray) -> tuple[np.ndarray, int]:
    """The largest 8-connected component of a {0,255} image -> ((H, W) bool, area)."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    if n <= 1:
        return np.zeros(binary.shape, bool), 0
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return labels == best, int(stats[best, cv2.CC_STAT_AREA])


def contours_of(mask: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Outer contour and inner contours (holes) of a single-component bool mask."""
    m = mask.astype(np.uint8)
    cs, hier = cv2.findContours(m, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    if not cs:
        return np.zeros((0, 2)), []
    hier = hier[0]
    outers = [i for i in range(len(cs)) if hier[i][3] < 0]
    oi = max(outers, key=lambda i: cv2.contourArea(cs[i]))
    inner = [cs[i] for i in range(len(cs)) if hier[i][3] == oi]
    inner.sort(key=lambda c: -cv2.contourArea(c))
    return (
        cs[oi].reshape(-1, 2).astype(np.float64),
        [c.reshape(-1, 2).astype(np.float64) for c in inner],
    )


def boundary_contours(mask: np.ndarray, *, supersample: int = 1) -> tuple[np.ndarray, list]:
    """``contours_of`` a bool mask, moved from the boundary pixels' centres onto the
    mask's edge (half a pixel outwards) and, for a mask rendered ``supersample`` times
    finer, scaled to image pixels (fine pixel i sits at (i + 0.5) / k - 0.5). The
    sub-pixel outline of an exact segmentation render, to measure perception against."""
    outer, inner = contours_of(mask)
    k = float(supersample)
    return (_on_edge(outer, 1.0) + 0.5) / k - 0.5, [
        (_on_edge(c, -1.0) + 0.5) / k - 0.5 for c in inner
    ]


def _on_edge(contour: np.ndarray, inward: float) -> np.ndarray:
    """A mask contour through boundary pixels' centres moved half a pixel outwards."""
    if len(contour) < 8:
        return contour.astype(np.float64)
    return contour + 0.5 * outward_normals(contour, inward=inward)


def segment_object(
    image: np.ndarray,
    name: str,
    settings: PerceptionSettings,
    *,
    view: str = "?",
    raw: np.ndarray | None = None,
    refine_outer: bool = True,
    refine_inner: bool = True,
) -> ObjectMask:
    """Segment one object ('peg' or 'hole') in one RGB image; raises SegmentationError.
    raw: the object's (H, W) uint8 {0, 255} mask from another segmenter (default: the
    HSV thresholds of ``settings``); the clean-up and the contours are the same.
    refine_outer / refine_inner False: the outer / inner contours are left on the mask's
    edge (not sub-pixel), for a caller that does not read them (faster)."""
    box, area, off = _component(image, name, settings, view=view, raw=raw)
    outer, inner = contours_of(box)
    outer, inner = outer + off, [c + off for c in inner]
    mask = _in_frame(box, off, image.shape[:2] if raw is None else raw.shape)
    # sub-pixel where the semantic points need it: the peg's outline, the opening's rim
    sub = settings.subpixel_contours
    if sub and refine_outer:  # the peg's outline; the fixture's (its far top edge: horizon)
        outer = object_edges(outer, image, name, inward=1.0)
    else:
        outer = _on_edge(outer, 1.0)
    if sub and name == "hole" and refine_inner:
        inner = [object_edges(c, image, name, inward=-1.0) for c in inner]
    else:
        inner = [_on_edge(c, -1.0) for c in inner]
    return ObjectMask(name=name, mask=mask, outer=outer, inner=inner, area_px=area)


def object_mask(
    image: np.ndarray,
    name: str,
    settings: PerceptionSettings,
    *,
    view: str = "?",
    raw: np.ndarray | None = None,
) -> np.ndarray:
    """``segment_object(...).mask`` without the contours (H, W) bool (faster); raises
    SegmentationError alike."""
    box, _, off = _component(image, name, settings, view=view, raw=raw)
    return _in_frame(box, off, image.shape[:2] if raw is None else raw.shape)


def _component(
    image: np.ndarray,
    name: str,
    settings: PerceptionSettings,
    *,
    view: str,
    raw: np.ndarray | None,
) -> tuple[np.ndarray, int, np.ndarray]:
    """The object's cleaned largest component in its box (``_largest_clean_component``);
    raises SegmentationError when it is smaller than ``settings.min_area_px``."""
    if name not in OBJECTS:
        raise ValueError(f"segment_object: object must be one of {OBJECTS}, got {name!r}")
    if raw is None:
        ranges = settings.peg_hsv if name == "peg" else settings.hole_hsv
        raw = hsv_mask(image, ranges)
    box, area, off = _largest_clean_component(raw, kernel_px=settings.morph_kernel_px)
    if area < settings.min_area_px:
        what = "perception.unet_model" if settings.segmenter == "unet" else f"perception.{name}_hsv"
        raise SegmentationError(
            f"{name} not found in the {view} image (largest {name} component has {area} px "
            f"< min_area_px={settings.min_area_px}); check {what} in the task "
            f"file and that the object is in view"
        )
    return box, area, off


def _in_frame(box: np.ndarray, off: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """A box's (h, w) bool mask at corner ``off`` (u, v) in a frame of ``shape`` (H, W)."""
    full = np.zeros(shape[:2], bool)
    full[off[1] : off[1] + box.shape[0], off[0] : off[0] + box.shape[1]] = box
    return full


def _largest_clean_component(raw: np.ndarray, *, kernel_px: int) -> tuple:
    """``clean_mask`` then ``largest_component`` of a {0, 255} mask (H, W), done in the box
    around its pixels (with a margin of zeros the clean-up cannot reach across, the
    result is the whole frame's) -> (the component's (h, w) bool mask in the box, its
    area, the box's corner (u, v) (2,) int)."""
    x, y, w, h = cv2.boundingRect(raw)
    m = kernel_px + 2
    y0, x0 = max(y - m, 0), max(x - m, 0)
    box = np.ascontiguousarray(raw[y0 : y + h + m, x0 : x + w + m])
    mask, area = largest_component(clean_mask(box, kernel_px=kernel_px))
    return mask, area, np.array([x0, y0])


def segment(image: np.ndarray, settings: PerceptionSettings, *, view: str = "?") -> dict:
    """Both objects in one view -> {'peg': ObjectMask, 'hole': ObjectMask}."""
    _check_image(image, f"segment({view})")
    raw = learned_masks(image, settings) or dict.fromkeys(OBJECTS)
    return {n: segment_object(image, n, settings, view=view, raw=raw[n]) for n in OBJECTS}


def learned_masks(image: np.ndarray, settings: PerceptionSettings) -> dict | None:
    """{'peg', 'hole'} -> (H, W) uint8 {0, 255} raw masks of a whole frame from the learned
    segmenter when ``settings.segmenter`` is ``unet`` (pass them to ``segment_object`` as
    ``raw``, cropped alike when it segments a window); None for ``hsv``."""
    if settings.segmenter != "unet":
        return None
    masks = unet_segmenter(settings.unet_model).segment(image)
    return {n: masks[n].astype(np.uint8) * 255 for n in OBJECTS}


@functools.lru_cache(maxsize=4)
def unet_segmenter(model_path: str | None):
    """The learned segmenter of ``perception.segmenter: unet``: the shipped stereo model or
    ``model_path``, with the stereo family's refinement (``unet.CHROMA``,
    ``unet.MAX_RESIDUAL``, ``unet.BY_AREA``). Loaded once per path (the loaded network is
    read-only; the cache keeps a run from reading the file every frame)."""
    from qpservo.perception.unet import (
        BY_AREA,
        CHROMA,
        FAMILY_MODELS,
        MAX_RESIDUAL,
        MODELS_DIR,
        UNetSegmenter,
    )

    path = model_path or MODELS_DIR / f"{FAMILY_MODELS['stereo']}.onnx"
    return UNetSegmenter(
        path,
        chroma=CHROMA["stereo"],
        max_residual=MAX_RESIDUAL["stereo"],
        by_area=BY_AREA["stereo"],
    )


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two bool masks of equal shape."""
    a = a.astype(bool)
    b = b.astype(bool)
    if a.shape != b.shape:
        raise ValueError(f"iou: mask shapes differ: {a.shape} vs {b.shape}")
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else np.count_nonzero(a & b) / union
