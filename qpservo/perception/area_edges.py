"""Sub-pixel edge points by area along the pixel grid: each contour pixel's edge position
along the image axis nearest its normal, from the summed colour coverage of the pixels
across the edge.

A straight edge rendered with a box (or multisample) filter covers each pixel of a row in
proportion to the area on the object's side, so along a row (or a column) the edge sits at
the window's start plus the summed coverage, for any edge phase. The coverage is the
object's colour score (``SCORE_WEIGHTS``: red excess for the fixture), which is zero for
any grey, so a grey strip at the edge does not move it.

Why (measured, docs/precision.md): ``segmentation.refine_contour`` finds the 50 % crossing
of a free-brightness unmixing of (inside, outside) colours along the contour's normal. At
the fixture's rim the render puts a third colour between the red top and the dark inside
(the lining's lit top, ~0.3 mm), which that unmixing reads as the opening: the crossing
moves 0.15-0.4 px into the red on the edges where the lining shows. The opening's
homography, fitted to those points, is then bent (its corners 0.2-0.5 px off their true
images), and with it the peg's bottom-face fit (``peg_projective``) and the hole point,
in opposite directions in the two views.
"""

from __future__ import annotations

import numpy as np

from qpservo.perception.segmentation import SCORE_WEIGHTS, contours_of, outward_normals

MIN_STEP = 20.0  # colour-score step across the edge for a point to count
MAX_OFFSET_PX = 1.5  # an edge farther than this from its contour pixel is not its own


def area_edge_points(
    contour: np.ndarray,
    image: np.ndarray,
    name: str,
    *,
    inward: float,
    reach_px: int = 3,
) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel edge points of a mask contour through boundary pixels' centres.

    contour: (N, 2) [px] in contour order, a mask's boundary pixel centres
    (``contours_of``) or a sub-pixel contour near them (each point is first taken to its
    nearest pixel centre; its normal is the contour's own);
    image: the (H, W, 3) RGB image; name: 'hole' or 'peg' (the colour score,
    ``SCORE_WEIGHTS``); inward: +1 for an outer contour, -1 for a hole's contour.
    Returns the points (N, 2) [px], each moved along the image axis nearest its outward
    normal, and a bool mask (N,) of those with a clear colour step whose edge lies within
    ``MAX_OFFSET_PX`` (the rest are left at their pixel centre)."""
    if reach_px < 2:
        raise ValueError(f"area_edge_points: reach_px must be >= 2, got {reach_px}")
    c = np.asarray(contour, float)
    if c.ndim != 2 or c.shape[1] != 2:
        raise ValueError(f"area_edge_points: contour must be (N, 2), got {c.shape}")
    if len(c) < 8:
        return c.copy(), np.zeros(len(c), bool)
    n = outward_normals(c, inward=inward)
    c = np.rint(c)
    along_u = np.abs(n[:, 0]) >= np.abs(n[:, 1])
    sign = np.sign(np.where(along_u, n[:, 0], n[:, 1]))
    step = np.where(along_u[:, None], [[1.0, 0.0]], [[0.0, 1.0]]) * sign[:, None]
    j = np.arange(-reach_px, reach_px + 1)
    pix = np.rint(c[:, None, :] + j[None, :, None] * step[:, None, :]).astype(int)
    h, w = image.shape[:2]
    pix[..., 0] = pix[..., 0].clip(0, w - 1)
    pix[..., 1] = pix[..., 1].clip(0, h - 1)
    score = image[pix[..., 1], pix[..., 0]].astype(float) @ SCORE_WEIGHTS[name]  # (N, K)
    inside, outside = score[:, :2].mean(axis=1), score[:, -2:].mean(axis=1)
    span = inside - outside
    clear = np.abs(span) > MIN_STEP
    cov = np.clip((score - outside[:, None]) / np.where(clear, span, 1.0)[:, None], 0.0, 1.0)
    # the object's side runs from half a pixel before the window's first pixel
    offset = cov.sum(axis=1) - reach_px - 0.5
    ok = clear & (np.abs(offset) <= MAX_OFFSET_PX)
    out = c.copy()
    out[ok] += offset[ok, None] * step[ok]
    return out, ok


def _by_area(rim: np.ndarray, image: np.ndarray, min_ok: float) -> np.ndarray | None:
    """The rim's points with a clear edge, measured by area, in order; None when fewer
    than ``min_ok`` of them have one."""
    pts, ok = area_edge_points(rim, image, "hole", inward=-1.0)
    return pts[ok] if len(pts) >= 8 and ok.mean() >= min_ok else None


def area_rim(mask: np.ndarray, image: np.ndarray, *, min_ok: float = 0.6) -> np.ndarray | None:
    """The fixture opening's rim (M, 2) [px] by area (``area_edge_points``): the largest
    inner contour of the fixture's (H, W) bool ``mask``, only its points with a clear edge,
    in contour order; None when there is no opening or fewer than ``min_ok`` of its points
    have one (the caller keeps its own rim)."""
    _, inner = contours_of(mask)
    return _by_area(inner[0], image, min_ok) if inner else None


def area_refined(rim: np.ndarray, image: np.ndarray, *, min_ok: float = 0.6) -> np.ndarray:
    """The opening's rim contour (M, 2) [px] re-measured by area (its points with a clear
    edge, in order), or ``rim`` itself when fewer than ``min_ok`` of them have one."""
    got = _by_area(rim, image, min_ok)
    return rim if got is None else got
