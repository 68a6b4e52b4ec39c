"""The part of a frame the tracker will read: a camera may read out only that region.

A fixed camera's frame is mostly table and background the tracker never looks at. Per view,
the tracker reads (``qpservo.perception.tracking``):

* LK's image pyramids around every tracked point (the chosen point and its supporting
  points): at pyramid level L the window of ``lk_win_px`` covers ``2^L`` times as many base
  pixels, and each level's pixels depend on a 5-tap neighbourhood of the level below;
* the semantic measurement's window: ``roi_half_px`` around the object's point (the object
  mask inside it, ``qpservo.perception.measure``).

:func:`read_box` bounds both for the next frame, given how far a point may move in one
frame. A camera that can read out a region (the simulator renders only it, a sensor's ROI
readout) then returns frames that are exact inside the box and 0 outside; the tracker's
outputs on such frames are the same as on full frames (``tests/perception/test_read_region``
replays recorded frames both ways). A box that covers most of the image is not worth it:
``None`` means "the whole frame".
"""

from __future__ import annotations

import numpy as np

#: a box (x0, y0, x1, y1) [px]: columns x0 <= u < x1, rows y0 <= v < y1
Box = tuple[int, int, int, int]

#: boxes covering more than this fraction of the image: read the whole frame
FULL_FRAME_FRACTION = 0.6


def lk_reach_px(win_px: int, levels: int) -> int:
    """How far from a tracked point pyramidal LK reads base-image pixels [px]: the window's
    half-width plus the bilinear step at the top level, scaled by ``2^levels``, plus the
    5-tap smoothing of each pyramid level (2 pixels of the level below, per level)."""
    if win_px < 1 or levels < 0:
        raise ValueError(f"LK window must be >= 1 px and levels >= 0, got {win_px}, {levels}")
    scale = 2**levels
    return int((win_px // 2 + 2) * scale + 2 * (scale - 1) + 2)


def read_box(
    windows: list[tuple[np.ndarray, int]],
    lk_points: np.ndarray,
    image_size: tuple[int, int],
    *,
    lk_reach: int,
    motion_px: float,
    align_px: int = 8,
) -> Box | None:
    """The box a tracker reads in the next frame, or None when it is most of the image.

    ``windows``: [(centre (2,) [px], half-size [px])] of the semantic measurement windows;
    ``lk_points`` (N, 2) [px]: every point LK tracks; ``image_size`` (W, H); ``motion_px``:
    how far a point may move before the next frame; ``align_px``: the box's corners snapped
    outwards to this grid (fewer distinct read-outs)."""
    w, h = image_size
    pts = [np.asarray(c, float).reshape(1, 2) for c, _ in windows]
    half = [float(r) + motion_px for _, r in windows]
    lk = np.asarray(lk_points, float).reshape(-1, 2)
    lo = [p - r for p, r in zip(pts, half, strict=True)] + [lk - (lk_reach + motion_px)]
    hi = [p + r for p, r in zip(pts, half, strict=True)] + [lk + (lk_reach + motion_px)]
    lo_xy, hi_xy = np.vstack(lo).min(axis=0), np.vstack(hi).max(axis=0)
    if not (np.isfinite(lo_xy).all() and np.isfinite(hi_xy).all()):
        return None
    a = max(1, int(align_px))
    x0 = max(0, int(np.floor(lo_xy[0] / a)) * a)
    y0 = max(0, int(np.floor(lo_xy[1] / a)) * a)
    x1 = min(w, int(np.ceil((hi_xy[0] + 1) / a)) * a)
    y1 = min(h, int(np.ceil((hi_xy[1] + 1) / a)) * a)
    if x1 <= x0 or y1 <= y0 or (x1 - x0) * (y1 - y0) > FULL_FRAME_FRACTION * w * h:
        return None
    return x0, y0, x1, y1


def check_box(box: Box, image_size: tuple[int, int]) -> Box:
    """``box`` as ints, or a ValueError that says what is wrong with it."""
    w, h = image_size
    try:
        x0, y0, x1, y1 = (int(b) for b in box)
    except (TypeError, ValueError):
        raise ValueError(f"a region is (x0, y0, x1, y1) in pixels, got {box!r}") from None
    if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
        raise ValueError(f"region {box!r} is not inside the {w}x{h} image with x0 < x1 and y0 < y1")
    return x0, y0, x1, y1


def blank_outside(image: np.ndarray, box: Box) -> np.ndarray:
    """A copy of ``image`` (H, W, ...) that is 0 outside ``box`` (what a region read-out
    returns; the tests compare the tracker on such frames with full frames)."""
    x0, y0, x1, y1 = check_box(box, (image.shape[1], image.shape[0]))
    out = np.zeros_like(image)
    out[y0:y1, x0:x1] = image[y0:y1, x0:x1]
    return out
