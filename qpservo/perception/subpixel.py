"""Sub-pixel edge points of a mask's contour, measured in the image's colours.

Two measurements of where an object's edge lies between a contour's pixels:

- :func:`refine_contour`: along each point's normal, the 50 % crossing of the colours
  unmixed as (inside, outside) with a free brightness, so a curved object's shading
  towards its silhouette does not move the edge (a fixed colour threshold would);
- :func:`area_edge_points`: along the image axis nearest the normal, the edge at the
  window's start plus the summed coverage of an object score that is zero for every
  background colour (``AREA_SCORES``): a box-filtered render covers each pixel of a row
  in proportion to the area on the object's side, for any edge phase, so a third colour
  between the object and its background does not move it.

:func:`object_edges` is what the segmentation's outlines use: the unmixing, and for the
peg the count by area on its downward-facing edges where its background is dark. There
the free brightness cannot tell the dark opening from the peg's own shading (with
``c_out`` near black, ``k alpha`` and ``alpha`` are one unknown), and the crossing moved
0.3-0.45 px into the peg on the square's bottom edges over the opening (measured against
supersampled segmentation renders, docs/precision.md).
"""

from __future__ import annotations

import cv2
import numpy as np


def outward_normals(contour: np.ndarray, *, inward: float = 1.0, k: int = 3) -> np.ndarray:
    """Unit normals (N, 2) of a closed contour (N, 2) pointing out of the region
    (``inward`` +1 for an outer contour, -1 for a hole's contour), from the chord over
    2 k neighbours."""
    c = contour.astype(np.float64)
    tang = np.roll(c, -k, axis=0) - np.roll(c, k, axis=0)
    tang /= np.maximum(np.linalg.norm(tang, axis=1, keepdims=True), 1e-9)
    normal = np.column_stack([tang[:, 1], -tang[:, 0]])  # one side; fix the sign below
    area2 = np.sum(c[:, 0] * np.roll(c[:, 1], -1) - np.roll(c[:, 0], -1) * c[:, 1])
    if area2 < 0:
        normal = -normal
    return normal * inward


SCORE_WEIGHTS = {  # per RGB channel: a colour-excess channel linear in coverage
    "peg": np.array([-0.5, 1.0, -0.5]),  # G - (R+B)/2: the green peg
    "hole": np.array([1.0, -0.5, -0.5]),  # R - (G+B)/2: the red fixture
}


def _coverage(rgb: np.ndarray) -> np.ndarray:
    """Object coverage of colour profiles rgb (N, K, 3), inside first, outside last ->
    (N, K), about 0..1, NaN rows where the colours inside and outside cannot be told
    apart this way.

    Each sample is unmixed as ``alpha * k * c_in + (1 - alpha) * c_out``: c_in is the
    object's colour just inside, c_out the colour just outside, and the brightness k is
    free, so the shading that darkens a curved object towards its silhouette (a
    cylinder's limbs) does not move the edge, as it does for a fixed colour threshold."""
    c_in = rgb[:, 1:4].mean(axis=1)
    c_out = rgb[:, -4:-2].mean(axis=1)
    a = np.stack([c_in, -c_out], axis=2)  # (N, 3, 2): (k alpha, alpha) -> colour - c_out
    ata = np.einsum("nci,ncj->nij", a, a)
    det = ata[:, 0, 0] * ata[:, 1, 1] - ata[:, 0, 1] ** 2
    rhs = np.einsum("nci,nkc->nki", a, rgb - c_out[:, None, :])  # (N, K, 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        alpha = (ata[:, 0, 0, None] * rhs[..., 1] - ata[:, 0, 1, None] * rhs[..., 0]) / det[:, None]
    parallel = det < 0.05 * ata[:, 0, 0] * ata[:, 1, 1] + 1e-9
    alpha[parallel] = np.nan
    return alpha


def refine_contour(
    contour: np.ndarray,
    image: np.ndarray,
    name: str,
    *,
    reach_px: float = 3.0,
    inward: float = 1.0,
) -> np.ndarray:
    """Sub-pixel edge positions of a pixel contour (N, 2) of object ``name``'s region in
    an RGB image.

    Along each point's normal the colours are sampled from ``reach_px`` inside to
    ``reach_px`` outside; where the object's colour score steps across the contour, the
    edge is where the coverage (``_coverage``; the score's midpoint when the colours
    cannot be unmixed) crosses 50 %. ``inward`` is +1 for an outer contour (region
    inside), -1 for a hole's contour. Points without a clear step keep their pixel
    position shifted half a pixel outwards (a mask's contour runs through pixel centres)."""
    if len(contour) < 8:
        return contour.copy()
    c = contour.astype(np.float64)
    normal = outward_normals(c, inward=inward)
    offs = np.linspace(-reach_px, reach_px, int(4 * reach_px) + 1)
    pts = (c[:, None, :] + offs[None, :, None] * normal[:, None, :]).astype(np.float32)
    rgb = cv2.remap(
        image, pts[..., 0], pts[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    ).astype(np.float64)  # (N, K, 3)
    prof = rgb @ SCORE_WEIGHTS[name]
    inside = prof[:, :3].mean(axis=1)
    outside = prof[:, -3:].mean(axis=1)
    edge = np.abs(inside - outside) > 20.0  # a clear colour step across the contour
    prof = (prof - 0.5 * (inside + outside)[:, None]) * np.sign(inside - outside)[:, None]
    cov = _coverage(rgb)
    unmixed = np.isfinite(cov).all(axis=1)
    prof[unmixed] = cov[unmixed] - 0.5  # > 0 inside, < 0 outside
    # the crossing from inside to outside nearest the pixel contour, per point
    cross = (prof[:, :-1] >= 0) & (prof[:, 1:] < 0)
    j = np.argmin(np.where(cross, np.abs(offs[:-1]), np.inf), axis=1)
    rows = np.arange(len(c))
    p0, p1 = prof[rows, j], prof[rows, j + 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        off = offs[j] + p0 / (p0 - p1) * (offs[1] - offs[0])
    ok = edge & cross[rows, j] & (np.abs(off) <= 1.5)
    out = c + 0.5 * normal
    out[ok] = c[ok] + off[ok, None] * normal[ok]
    return out


AREA_SCORES = {  # per RGB channel: zero for the backgrounds of each object's edges
    "peg": np.array([0.0, 1.0, -1.0]),  # G - B: ~0 for the red fixture, greys, the dark
    "hole": np.array([1.0, -0.5, -0.5]),  # R - (G+B)/2: 0 for any grey
}
MIN_STEP = 20.0  # area score's step across the edge for a point to count
MAX_OFFSET_PX = 1.5  # an edge farther than this from its contour pixel is not its own
DARK_FRACTION = 0.6  # a background this much darker than the object is "dark"


def _axis_samples(contour: np.ndarray, image: np.ndarray, inward: float, reach_px: int):
    """Each contour point's nearest pixel centre c (N, 2), its step along the image axis
    nearest its outward normal (N, 2), and the RGB colours (N, 2 reach + 1, 3) of the
    pixels c + j step, j = -reach..reach (inside first)."""
    n = outward_normals(contour, inward=inward)
    c = np.rint(contour)
    along_u = np.abs(n[:, 0]) >= np.abs(n[:, 1])
    sign = np.sign(np.where(along_u, n[:, 0], n[:, 1]))
    step = np.where(along_u[:, None], [[1.0, 0.0]], [[0.0, 1.0]]) * sign[:, None]
    j = np.arange(-reach_px, reach_px + 1)
    pix = np.rint(c[:, None, :] + j[None, :, None] * step[:, None, :]).astype(int)
    h, w = image.shape[:2]
    pix[..., 0] = pix[..., 0].clip(0, w - 1)
    pix[..., 1] = pix[..., 1].clip(0, h - 1)
    return c, step, image[pix[..., 1], pix[..., 0]].astype(float)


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
    image: the (H, W, 3) RGB image; name: 'hole' or 'peg' (the score, ``AREA_SCORES``);
    inward: +1 for an outer contour, -1 for a hole's contour.
    Returns the points (N, 2) [px], each moved along the image axis nearest its outward
    normal, and a bool mask (N,) of those with a clear score step whose edge lies within
    ``MAX_OFFSET_PX`` (the rest are left at their pixel centre)."""
    if reach_px < 2:
        raise ValueError(f"area_edge_points: reach_px must be >= 2, got {reach_px}")
    c = np.asarray(contour, float)
    if c.ndim != 2 or c.shape[1] != 2:
        raise ValueError(f"area_edge_points: contour must be (N, 2), got {c.shape}")
    if len(c) < 8:
        return c.copy(), np.zeros(len(c), bool)
    c, step, rgb = _axis_samples(c, image, inward, reach_px)
    return _count(c, step, rgb @ AREA_SCORES[name], reach_px)


def _count(
    c: np.ndarray, step: np.ndarray, score: np.ndarray, reach_px: int
) -> tuple[np.ndarray, np.ndarray]:
    """``area_edge_points``' count from the pixel centres c (N, 2), their axis steps (N, 2)
    and the score samples (N, 2 reach + 1) across the edge (inside first)."""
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


def dark_beyond(contour: np.ndarray, image: np.ndarray, *, inward: float, reach_px: int = 3):
    """(N,) bool: the contour points (N, 2) whose outside, within ``reach_px`` along the
    image axis nearest the normal, holds a pixel darker (sum of RGB) than
    ``DARK_FRACTION`` of the object's two innermost samples."""
    _, _, rgb = _axis_samples(np.asarray(contour, float), image, inward, reach_px)
    return _dark(rgb, reach_px)


def _dark(rgb: np.ndarray, reach_px: int) -> np.ndarray:
    """``dark_beyond`` from the RGB samples (N, 2 reach + 1, 3) across the edge."""
    bright = rgb.sum(axis=2)
    return bright[:, reach_px + 1 :].min(axis=1) < DARK_FRACTION * bright[:, :2].mean(axis=1)


def object_edges(contour: np.ndarray, image: np.ndarray, name: str, *, inward: float = 1.0):
    """The sub-pixel outline (N, 2) [px] of a contour through ``name``'s boundary pixel
    centres (N, 2): ``refine_contour``, and for the peg ``area_edge_points`` on the edges
    that face down in the image (outward normal within 45 degrees of +v: the bottom face's
    edges) where the background is dark (``dark_beyond``) and the count has a clear step.
    Not on the sides: there a prism's grazing faces are narrower than the window, the
    count's inside colour is another face's, and it read 0.19-0.29 px into the peg over
    the opening (hexagon trial 2, docs/precision.md)."""
    out = refine_contour(contour, image, name, inward=inward)
    if name != "peg" or len(contour) < 8:
        return out
    reach = 3
    c, step, rgb = _axis_samples(np.asarray(contour, float), image, inward, reach)
    pts, ok = _count(c, step, rgb @ AREA_SCORES[name], reach)
    ok &= _dark(rgb, reach) & (step[:, 1] > 0)  # the step is +v where the normal faces down
    out[ok] = pts[ok]
    return out
