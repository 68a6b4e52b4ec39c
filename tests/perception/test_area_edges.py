"""Sub-pixel edges by area along the pixel grid (``qpservo.perception.area_edges``): on a
synthetic opening rendered with exact pixel coverage, and on rendered start frames
against the true projections of the fixture's 3D rim corners (the opening's homography,
from which the peg's bottom-face fit and the hole point are taken)."""

import numpy as np
import pytest

from qpservo.perception.area_edges import area_rim
from qpservo.perception.geometry import apply_homography, polyline_distance, unit_polygon
from qpservo.perception.segmentation import contours_of
from qpservo.perception.subpixel import area_edge_points
from qpservo.task.spec import Task

RED, DARK = np.array([255.0, 35.0, 35.0]), np.array([29.0, 29.0, 31.0])
GREY = np.array([55.0, 55.0, 57.0])  # the lining's lit top seen just inside the rim


def _opening(corners: np.ndarray, size=(120, 120), k: int = 32, band_px: float = 0.0) -> np.ndarray:
    """An RGB image (H, W, 3) uint8: red everywhere but a dark convex polygon (corners
    (n, 2) [px], pixel centres at integers), each pixel's colour mixed by its exact
    coverage (k x k samples per pixel)."""
    h, w = size
    s = (np.arange(k) + 0.5) / k - 0.5
    uu = (np.arange(w)[:, None] + s).ravel()[None, :]  # fine samples (1, W k)
    vv = (np.arange(h)[:, None] + s).ravel()[:, None]  # (H k, 1)
    inside = np.ones((h * k, w * k), bool)
    deep = np.ones((h * k, w * k), bool)
    c = corners.mean(axis=0)
    for p, q in zip(corners, np.roll(corners, -1, axis=0), strict=True):
        nrm = np.array([q[1] - p[1], p[0] - q[0]])
        nrm *= np.sign((c - p) @ nrm) / np.hypot(*nrm)
        dist = (uu - p[0]) * nrm[0] + (vv - p[1]) * nrm[1]
        inside &= dist > 0
        deep &= dist > band_px
    dark = (deep).reshape(h, k, w, k).mean(axis=(1, 3))[..., None]
    grey = (inside & ~deep).reshape(h, k, w, k).mean(axis=(1, 3))[..., None]
    return np.round(dark * DARK + grey * GREY + (1 - dark - grey) * RED).astype(np.uint8)


def _edge_offsets(pts: np.ndarray, corners: np.ndarray) -> list[float]:
    """Per edge of the polygon corners (n, 2), the mean signed offset [px] of the points
    (N, 2) near it (more than 3 px from a corner), positive into the opening."""
    c = corners.mean(axis=0)
    far = np.linalg.norm(pts[:, None] - corners[None], axis=2).min(axis=1) > 3
    out = []
    for p, q in zip(corners, np.roll(corners, -1, axis=0), strict=True):
        t = (q - p) / np.linalg.norm(q - p)
        n = np.array([-t[1], t[0]])
        n *= np.sign((c - p) @ n)
        d = (pts - p) @ n
        out.append(float(d[far & (np.abs(d) < 1.5)].mean()))
    return out


def _square(angle_deg: float) -> np.ndarray:
    a = np.radians(angle_deg)
    return 60.3 + 22.0 * np.array(
        [[np.cos(a + t), np.sin(a + t)] for t in np.arange(4) * np.pi / 2]
    )


@pytest.mark.parametrize("band_px", [0.0, 0.25])
@pytest.mark.parametrize("angle_deg", [0.0, 13.0, 26.57, 37.0])
def test_area_edges_have_no_edge_offset(angle_deg, band_px):
    """A square opening turned so that its edges take slopes like the rendered rim's
    (26.57 deg: one pixel across per two rows), with and without a thin grey band just
    inside the rim (the lining's lit top in the render): every edge's points sit on the
    true edge (mean offset < 0.03 px, each point < 0.1 px; the test render is exact to
    1/64 px)."""
    corners = _square(angle_deg)
    img = _opening(corners, band_px=band_px)
    mask = img.astype(float) @ np.array([1.0, -0.5, -0.5]) > 100  # the red fixture
    _, inner = contours_of(mask)
    pts, ok = area_edge_points(inner[0], img, "hole", inward=-1.0)
    assert ok.mean() > 0.9
    d = polyline_distance(pts[ok], np.vstack([corners, corners[:1]]))
    far = np.linalg.norm(pts[ok, None] - corners[None], axis=2).min(axis=1) > 3
    assert d[far].max() < 0.1, d.max()
    assert np.abs(_edge_offsets(pts[ok], corners)).max() < 0.03
    rim = area_rim(mask, img)
    assert rim is not None and len(rim) == ok.sum()


def test_the_crossing_refinement_is_pulled_by_the_grey_band():
    """What the area count replaces: ``refine_contour``'s 50 % crossing of the unmixed
    coverage takes the grey band for the opening, and its points sit 0.14-0.26 px into the
    red on every edge (the rendered rim: 0.2-0.4 px on the edges where the lining's top
    shows)."""
    from qpservo.perception.subpixel import refine_contour

    corners = _square(13.0)
    img = _opening(corners, band_px=0.25)
    mask = img.astype(float) @ np.array([1.0, -0.5, -0.5]) > 100
    _, inner = contours_of(mask)
    old = refine_contour(inner[0], img, "hole", inward=-1.0)
    assert max(_edge_offsets(old, corners)) < -0.1


def test_area_edge_points_rejects_bad_input():
    img = np.zeros((10, 10, 3), np.uint8)
    with pytest.raises(ValueError, match="reach_px"):
        area_edge_points(np.zeros((10, 2)), img, "hole", inward=-1.0, reach_px=1)
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        area_edge_points(np.zeros((10, 3)), img, "hole", inward=-1.0)
    pts, ok = area_edge_points(np.zeros((3, 2)), img, "hole", inward=-1.0)
    assert len(pts) == 3 and not ok.any()


sw = pytest.importorskip("sim.world")


def _start_frame(pair: str, trial: int, seed: int):
    """The start frame's images, the true projections of the opening's corners {view:
    (n, 2)} [px] and of the hole point {view: (2,)} (the world's 3D geometry)."""
    task = Task.from_yaml(f"tasks/{pair}.yaml")
    n = {"square": 4, "hexagon": 6, "cylinder": 24}[pair]
    with sw.open_world(task, seed=seed, trial=trial) as w:
        images = dict(zip(("left", "right"), w.capture(), strict=True))
        rot = w.data.site_xmat[w.ids.hole_site].reshape(3, 3).copy()
        tr = w.truth()
        inr = task.hole.size_m / 2 if n == 4 else task.hole.size_m * np.cos(np.pi / 6)
        ang = np.pi / n + 2 * np.pi * np.arange(n) / n
        circ = inr / np.cos(np.pi / n)
        xyz = tr.hole_point + circ * (
            np.cos(ang)[:, None] * rot[:, 0] + np.sin(ang)[:, None] * rot[:, 1]
        )
        corners = {v: np.array([w.project(v, p) for p in xyz]) for v in images}
    return task, n, images, corners, dict(tr.hole_px)


@pytest.mark.parametrize(
    ("pair", "trial", "seed"), [("square", 2, 1833931214), ("hexagon", 3, 660771836)]
)
def test_opening_homography_from_the_area_rim_meets_the_true_corners(pair, trial, seed):
    """The start plane's homography maps the unit polygon within 0.2 px of the true
    corners' images (from the rim that ``refine_contour`` gives, as before: 0.43 / 0.51 px
    off in these frames)."""
    from qpservo.perception.measure import start_plane
    from qpservo.perception.segmentation import segment_object

    task, n, images, corners, _ = _start_frame(pair, trial, seed)
    worst_old = 0.0
    for v, img in images.items():
        m = segment_object(img, "hole", task.perception)
        for mask in (m.mask, None):
            plane = start_plane(task, img, m.inner[0], m.outer, mask=mask)
            est = apply_homography(plane.homography, unit_polygon(n))
            err = np.linalg.norm(est[:, None] - corners[v][None], axis=2).min(axis=1).max()
            if mask is None:
                worst_old = max(worst_old, err)
            else:
                assert err < 0.2, (v, err)
    assert worst_old > 0.3  # the staircase offsets this replaces, in one view at least


@pytest.mark.parametrize(
    ("pair", "trial", "seed"), [("square", 2, 1833931214), ("hexagon", 2, 1512012769)]
)
def test_polygonal_hole_point_by_area_has_no_stereo_depth_bias(pair, trial, seed):
    """The selection's hole point (``observe``): within 0.1 px of the true projection in
    each view, and its u errors' antisymmetric part (what moves the peg along the stereo
    depth direction, ~2.8 mm per px at the rim) under 0.03 px."""
    task, _, images, _, hole_px = _start_frame(pair, trial, seed)
    _assert_hole_point(task, images, hole_px, within_px=0.1, antisym_px=0.03)


def _assert_hole_point(task, images, hole_px, *, within_px: float, antisym_px: float):
    from qpservo.perception.observe import observe

    obs = observe(task, images)
    err = {v: obs.views[v].semantic["hole"]["hole_top_center"] - hole_px[v] for v in images}
    for v, e in err.items():
        assert np.hypot(*e) < within_px, (v, e)
    assert abs(err["left"][0] - err["right"][0]) / 2 < antisym_px, err


@pytest.mark.parametrize(("trial", "seed"), [(1, 2745229729), (2, 0)])
def test_round_hole_point_by_area(trial, seed):
    """The round opening's selection point (the pole of the horizon with respect to the
    rim's ellipse, both from the rim by area): within 0.15 px of the true projection (the
    crossing refinement's rim: +0.17 px v bias on average, up to 0.29 px)."""
    task, _, images, _, hole_px = _start_frame("cylinder", trial, seed)
    _assert_hole_point(task, images, hole_px, within_px=0.15, antisym_px=0.05)
