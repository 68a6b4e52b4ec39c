"""A CAD-style template for ``match_bench.py --renders DIR --teach polygon``: the shape
model taught from the part's geometry instead of from a segmenter's mask.

The taught view's top-face polygons (``truth.json``'s ``template.region``, written by
``port_renders.py`` from the port's known geometry projected through the desired camera
pose: the same geometry the bench scores every frame against) are drawn by exact area
coverage (``qpservo.testing.shapes.coverage``) and handed to ``ShapeModel.from_mask``. So
the template's area is the polygon's, not a renderer's or a segmenter's mask's.

Two constructions (``match_renders.py``'s ``@poly`` and ``@polymask`` sources):

* :func:`polygon_model` (``exact=True``): edge points and directions from the coverage's
  contours (``mask_contours``, as any mask template), the region's boundaries the polygons
  themselves, so ``Match.region`` is the CAD polygon carried by the matched pose;
* ``exact=False``: plain ``ShapeModel.from_mask`` of the coverage, whose region boundary is
  the 0.5 iso-line of the bilinear coverage (measured on the port's taught view: 0.19 %
  larger than the polygons, see docs/shape_match.md).

:func:`construction_check` compares the model with the polygons independently: the area of
the model's region (its boundary contours, shoelace) against the polygons' shoelace area,
its centroid against theirs, and the distance of the model's boundary points to the
polygons' edges.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from qpservo.perception.shape_match import Region, ShapeModel
from qpservo.perception.shape_match.contour import EdgeContour, mask_contours
from qpservo.perception.shape_match.region import orient
from qpservo.testing.shapes import Pose, Shape, coverage


def region_of(region: dict) -> Region:
    """truth.json's {"outer": [[[u, v], ...], ...], "holes": [...]} [px] -> a Region."""
    try:
        outer = tuple(orient(np.asarray(c, float), hole=False) for c in region["outer"])
        holes = tuple(orient(np.asarray(c, float), hole=True) for c in region.get("holes", []))
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(
            f"polygon template: the region must be {{'outer': [polygons], 'holes': [...]}} of "
            f"(u, v) pixel points, got {str(region)[:80]!r} ({exc})"
        ) from exc
    if not outer or any(p.ndim != 2 or p.shape[1] != 2 or len(p) < 3 for p in (*outer, *holes)):
        raise ValueError("polygon template: every polygon needs >= 3 (u, v) points")
    return Region(outer, holes)


def polygon_coverage(region: dict, size_wh: tuple[int, int]) -> np.ndarray:
    """The region's exact area coverage (H, W) float32 in [0, 1] (even-odd over all its
    polygons: the port's outer boundaries are disjoint and its hole is inside the ring)."""
    r = region_of(region)
    return coverage(Shape("region", (*r.outer, *r.holes)), Pose(0.0, 0.0), size_wh)


def _with_polygons(contours: list[EdgeContour], r: Region) -> list[EdgeContour]:
    """Each coverage contour's boundary replaced by its polygon (same hole flag, nearest
    centroid); every polygon used once."""
    polys = [(p, False) for p in r.outer] + [(p, True) for p in r.holes]
    if len(contours) != len(polys):
        raise ValueError(
            f"polygon template: the coverage has {len(contours)} contours, the region "
            f"{len(polys)} polygons; the polygons must be disjoint, >= 12 px around"
        )
    left, out = list(range(len(polys))), []
    for c in contours:
        mid = c.points.mean(axis=0)
        cand = [i for i in left if polys[i][1] == c.hole]
        if not cand:
            raise ValueError("polygon template: a coverage contour has no polygon of its kind")
        i = min(cand, key=lambda j: float(np.hypot(*(polys[j][0].mean(axis=0) - mid))))
        left.remove(i)
        out.append(replace(c, boundary=polys[i][0]))
    return out


def polygon_model(
    region: dict, size_wh: tuple[int, int], *, exact: bool = True, **options
) -> ShapeModel:
    """A model of the region's polygons drawn into a (W, H) = size_wh image: exact, its
    region boundaries the polygons themselves; else ``ShapeModel.from_mask`` of the drawing.
    options as ``from_mask`` (scale_range, anisotropic, ...)."""
    cov = polygon_coverage(region, size_wh)
    if not exact:
        return ShapeModel.from_mask(cov, **options)
    return ShapeModel(_with_polygons(mask_contours(cov), region_of(region)), cov, **options)


def model_region(model: ShapeModel) -> Region:
    """The model's own region (its boundary contours, in template pixels): what a match at
    the identity pose returns as ``Match.region``."""
    outer = tuple(p + model.ref for p, hole in model.contours if not hole)
    holes = tuple(p + model.ref for p, hole in model.contours if hole)
    return Region(outer, holes)


def _point_segment_px(p: np.ndarray, polys: tuple[np.ndarray, ...]) -> np.ndarray:
    """(N,) distance [px] of points (N, 2) to the nearest edge of any polygon."""
    a = np.vstack(polys)
    b = np.vstack([np.roll(q, -1, axis=0) for q in polys])
    d = b - a
    t = np.einsum("nmk,mk->nm", p[:, None, :] - a[None], d) / np.maximum(
        np.einsum("mk,mk->m", d, d), 1e-12
    )
    foot = a[None] + np.clip(t, 0.0, 1.0)[..., None] * d[None]
    return np.min(np.linalg.norm(p[:, None, :] - foot, axis=2), axis=1)


def construction_check(model: ShapeModel, region: dict) -> dict:
    """The model against the polygons: area_pct (model region's area / polygons' shoelace
    area - 1, [%]), centroid_px, boundary_px (median / max distance of the model's
    boundary points to the polygons' edges [px]), edge_px (the same for its edge points,
    the smoothed iso-line the score uses), paired_px (the largest over contours of the median
    distance of a contour's edge points to its own boundary: a boundary given to the wrong
    contour shows here), contours (model's, polygons')."""
    truth = region_of(region)
    mine = model_region(model)
    polys = (*truth.outer, *truth.holes)
    dist = np.concatenate([_point_segment_px(p + model.ref, polys) for p, _ in model.contours])
    edge = _point_segment_px(model.points + model.ref, polys)
    lv = model.levels[0]
    paired = max(
        float(np.median(_point_segment_px(lv.points[lv.contour == i], (b,))))
        for i, (b, _) in enumerate(model.contours)
    )
    return {
        "area_pct": float(100 * (mine.area / truth.area - 1)),
        "polygon_area_px2": float(truth.area),
        "centroid_px": float(np.hypot(*(mine.centroid - truth.centroid))),
        "boundary_px_median": float(np.median(dist)),
        "boundary_px_max": float(dist.max()),
        "edge_px_median": float(np.median(edge)),
        "edge_px_max": float(edge.max()),
        "paired_px": paired,
        "contours": (len(model.contours), len(truth.outer) + len(truth.holes)),
    }
