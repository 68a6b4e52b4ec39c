"""The hole's semantic points and its top plane (the opening's conic and, for a polygonal
opening, its homography) from the fixture's mask.

The fixture's top face is red and the hole's walls and bottom are not, so the red mask has
an inner contour, the opening's top rim. Its area centroid is the opening centre (affine
images keep centroids; a polygonal rim's centre is the centre's image under the rim's
fitted homography, exact under perspective; with the horizon, a round rim's centre is
the pole of the horizon, exact too); rim points next to the peg are treated as occluded,
and a partly occluded round rim is fitted with an ellipse on the visible arc. A polygonal
rim that is occluded gives no value.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from qpservo.perception.area_edges import area_refined
from qpservo.perception.geometry import (
    apply_homography,
    circle_homography,
    closed_polygon_vertices,
    diagonals_intersection,
    fit_ellipse,
    horizon_of_concentric,
    plane_conic,
    pole_center,
    polyline_distance,
    unit_polygon,
)
from qpservo.perception.points import SemanticError
from qpservo.perception.segmentation import contours_of, largest_component
from qpservo.perception.subpixel import area_edge_points


@dataclass(frozen=True)
class HolePlane:
    """The hole fixture's top plane as one view sees it.

    conic: ``plane_conic`` (2, 2), the opening's ellipse (its foreshortening);
    homography: ``plane_homography`` (3, 3) for a polygonal opening, ``circle_homography``
    for a round one whose horizon was measured, else None;
    horizon: the vanishing line (3,) of horizontal planes, a u + b v + c = 0 (from the
    homography, or from the fixture's outer top edge around a round opening), else None.
    The images of circle centres on horizontal planes (the opening's, the peg's bottom
    face's) are the poles of this line (``geometry.pole_center``), not ellipse centres."""

    conic: np.ndarray
    homography: np.ndarray | None = None
    horizon: np.ndarray | None = None


def hole_plane(
    rim: np.ndarray,
    shape: str,
    *,
    outer: np.ndarray | None = None,
    occluder: np.ndarray | None = None,
) -> HolePlane:
    """HolePlane from the opening's rim contour (M, 2) [px] and the hole's shape name.

    outer: the fixture mask's outer contour (K, 2) [px]; around a round opening, its far
    arc (the top face's outer edge, concentric with the rim) gives the horizon. occluder:
    (H, W) bool mask of what may cover that edge (the peg)."""
    n_sides = {"square": 4, "hexagon": 6}.get(shape)
    homography = horizon = None
    if n_sides is not None:
        try:
            homography = plane_homography(rim, n_sides)
        except SemanticError:
            homography = None
    if homography is not None:
        horizon = np.linalg.inv(homography).T @ np.array([0.0, 0.0, 1.0])
    elif outer is not None and len(rim) >= 12:
        center, q = fit_ellipse(rim)
        horizon = horizon_of_concentric(center, q, far_arc(outer, occluder=occluder))
        if horizon is not None:
            homography = circle_homography(center, q, horizon)
    return HolePlane(plane_conic(rim), homography, horizon)


def far_arc(outer: np.ndarray, *, occluder: np.ndarray | None = None, margin_px: float = 3.0):
    """The far part (K, 2) of a fixture's outer contour (N, 2) [px]: the top face's outer
    edge above the tangent points of the side silhouette (below them the contour runs down
    the outer wall and along its foot), without points within ``margin_px`` of the occluder."""
    if len(outer) < 12:
        return np.zeros((0, 2))
    u = outer[:, 0]
    tangent_v = []
    for side in (u <= u.min() + 0.75, u >= u.max() - 0.75):
        tangent_v.append(outer[side, 1].min())
    sel = outer[:, 1] < min(tangent_v) - margin_px
    if occluder is not None and occluder.any():
        k = 2 * int(np.ceil(margin_px)) + 1
        occ = cv2.dilate(occluder.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
        h, w = occ.shape
        ui = np.clip(np.round(outer[:, 0]).astype(int), 0, w - 1)
        vi = np.clip(np.round(outer[:, 1]).astype(int), 0, h - 1)
        sel &= ~occ[vi, ui]
    return outer[sel]


def plane_homography(hole_inner: np.ndarray, n_sides: int) -> np.ndarray:
    """Homography (3, 3) from the hole's top plane to the image, the plane in units of
    the opening's circumradius about its centre, fitted to a polygonal opening's rim
    contour (M, 2) [px] (corners first, then the whole rim); raises SemanticError.

    Every horizontal plane's image is this homography composed with a planar
    similarity: parallel planes share the vanishing line, and the homology between
    their images only scales and shifts the plane's coordinates. That makes the fit of
    the peg's bottom face (``fit_polygon_projective``) exact under perspective."""
    from scipy.optimize import least_squares

    verts = closed_polygon_vertices(hole_inner, n_sides)
    unit = unit_polygon(n_sides)
    h, _ = cv2.findHomography(unit, verts, 0)
    if h is None or abs(h[2, 2]) < 1e-12:
        raise SemanticError("degenerate hole opening: no homography to its corners")
    closed = np.vstack([unit, unit[:1]])

    def resid(x: np.ndarray) -> np.ndarray:
        return polyline_distance(
            hole_inner, apply_homography(np.append(x, 1.0).reshape(3, 3), closed)
        )

    r = least_squares(resid, (h / h[2, 2]).ravel()[:8], loss="soft_l1", f_scale=1.0, x_scale="jac")
    return np.append(r.x, 1.0).reshape(3, 3)


def hole_points(
    inner: list[np.ndarray],
    shape: str,
    *,
    occluder: np.ndarray | None = None,
    mask: np.ndarray | None = None,
    occlusion_margin_px: int = 3,
    min_visible: float = 0.6,
    horizon: np.ndarray | None = None,
    image: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Named semantic points of the hole opening from the red mask's inner contours.

    inner: inner contours of the fixture's mask, largest first, each (M, 2) [px].
    occluder: (H, W) bool mask of whatever may cover the rim (the peg), or None.
    mask: the fixture's (H, W) bool mask; with an occluder, the opening is taken from
    (mask | occluder) so a peg that cuts the red ring still leaves an inner contour.
    horizon: the view's vanishing line of horizontal planes (``HolePlane.horizon``); a
    round opening's centre is then the pole of that line, exact under perspective (without
    it, the ellipse's centre, a few tenths of a pixel below the true centre's image).
    Raises SemanticError when the opening is not visible enough.

    image: the (H, W, 3) RGB image the contours come from; the rim is then re-measured
    by area along the pixel grid (``area_edges``) before a polygonal opening's homography
    or a round one's ellipse gives the centre.

    The opening closed with the peg's pixels is traced on the pixel grid (no sub-pixel
    edge). When that trace fails (e.g. the polygon test) while the peg does not reach the
    fixture's mask (it cannot occlude the rim), the given ``inner`` contours are measured
    instead, then the rim of the mask opened by a 5 px disc (:func:`despurred_rim`: a few
    stray red pixels inside the opening cost the polygon test a corner).
    """

    def measure(contours: list[np.ndarray]) -> dict[str, np.ndarray]:
        return _opening_points(
            contours,
            shape,
            occluder=occluder,
            occlusion_margin_px=occlusion_margin_px,
            min_visible=min_visible,
            horizon=horizon,
            image=image,
        )

    if mask is None:
        return measure(inner)
    occluded = occluder is not None and bool(occluder.any())
    first = inner
    if occluded:
        # the peg may cut the red ring: close it with the peg's pixels, whose rim points
        # then count as occluded
        both, _ = largest_component(((mask | occluder) * 255).astype(np.uint8))
        first = contours_of(both)[1]
    try:
        return measure(first)
    except SemanticError as exc:
        if occluder is not None and occluded and _touches(occluder, mask, occlusion_margin_px):
            raise
        for fallback in (lambda: inner if occluded else [], lambda: despurred_rim(mask)):
            contours = fallback()
            if contours:
                try:
                    return measure(contours)
                except SemanticError:
                    pass
        raise exc


def despurred_rim(mask: np.ndarray, *, disc_px: int = 5) -> list[np.ndarray]:
    """Inner contours (largest first, each (M, 2) [px], pixel trace) of the fixture's mask
    (H, W) bool opened by a ``disc_px`` disc: red protrusions thinner than the disc into
    the opening are gone; a convex opening's corners are kept (the red side of each is a
    reflex corner, which an opening keeps)."""
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (disc_px, disc_px))
    opened = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, disc)
    comp, _ = largest_component(opened * 255)
    return contours_of(comp)[1]


def _near(occluder: np.ndarray, margin_px: int) -> np.ndarray:
    """(H, W) bool: the pixels within ``margin_px`` + 1 of the occluder (H, W) bool."""
    k = 2 * margin_px + 3
    return cv2.dilate(occluder.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)


def _touches(occluder: np.ndarray, mask: np.ndarray, margin_px: int) -> bool:
    """Whether the occluder (H, W) bool comes within ``margin_px`` + 1 of the mask (H, W)."""
    return bool(np.any(_near(occluder, margin_px) & mask))


def _visible(rim: np.ndarray, occluder: np.ndarray | None, margin_px: int) -> np.ndarray:
    """(M,) bool: the rim points (M, 2) [px] not within ``margin_px`` + 1 of the occluder."""
    if occluder is None or not occluder.any():
        return np.ones(len(rim), bool)
    occ = _near(occluder, margin_px)
    h, w = occ.shape
    ui = np.clip(np.round(rim[:, 0]).astype(int), 0, w - 1)
    vi = np.clip(np.round(rim[:, 1]).astype(int), 0, h - 1)
    return ~occ[vi, ui]


def _opening_points(
    inner: list[np.ndarray],
    shape: str,
    *,
    occluder: np.ndarray | None,
    occlusion_margin_px: int,
    min_visible: float,
    horizon: np.ndarray | None,
    image: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """:func:`hole_points` on given inner contours (largest first)."""
    if not inner or len(inner[0]) < 12:
        raise SemanticError(
            "hole fixture mask has no inner contour (the opening is not visible, or the "
            "hole's walls are segmented as red too)"
        )
    rim = inner[0]
    visible = _visible(rim, occluder, occlusion_margin_px)
    frac = visible.mean()
    pts: dict[str, np.ndarray] = {}
    n_sides = {"square": 4, "hexagon": 6}.get(shape)
    if frac > 0.995 and n_sides is not None:
        fit_rim = rim if image is None else area_refined(rim, image)
        try:  # the whole rim's homography: less noisy than the corners' diagonals
            center = apply_homography(plane_homography(fit_rim, n_sides), np.zeros((1, 2)))[0]
        except SemanticError:
            center = diagonals_intersection(closed_polygon_vertices(rim, n_sides))
        vis = rim
    elif frac > 0.995 and horizon is None:
        m = cv2.moments(rim.astype(np.float32))
        if m["m00"] <= 0:
            raise SemanticError("hole opening has zero area")
        center = np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])
        vis = rim
    elif shape == "cylinder" and frac >= min_visible and visible.sum() >= 12:
        vis = rim[visible]
        if image is not None:  # the visible rim re-measured by area, if most has an edge
            by_area, ok = area_edge_points(rim, image, "hole", inward=-1.0)
            if (visible & ok).sum() >= max(12, 0.6 * visible.sum()):
                vis = by_area[visible & ok]
        center, q = fit_ellipse(vis)
        if horizon is not None:
            center = pole_center(center, q, horizon)
    else:
        raise SemanticError(
            f"hole opening is {100 * (1 - frac):.0f}% occluded; cannot measure its centre"
        )
    pts["hole_top_center"] = center
    for name, idx in (
        ("hole_far_rim", np.argmin(vis[:, 1])),
        ("hole_near_rim", np.argmax(vis[:, 1])),
        ("hole_left_rim", np.argmin(vis[:, 0])),
        ("hole_right_rim", np.argmax(vis[:, 0])),
    ):
        pts[name] = vis[idx].astype(float)
    return pts
