"""Shape-based matching on synthetic images rendered at known sub-pixel poses."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from qpservo.perception.shape_match import (
    Region,
    ShapeMatchError,
    ShapeModel,
    polygon_moments,
)
from qpservo.testing.shapes import (
    Lighting,
    Pose,
    Shape,
    bracket,
    coverage,
    keyed_ring,
    render,
    ring,
)

C0 = np.array([130.0, 125.0])  # where the template's shape origin sits in its mask


def model_of(shape: Shape, **options) -> ShapeModel:
    return ShapeModel.from_mask(coverage(shape, Pose(*C0), (260, 250)), **options)


@pytest.fixture(scope="module")
def keyed():
    return model_of(keyed_ring())


@pytest.fixture(scope="module")
def plain():
    return model_of(ring())


@pytest.fixture(scope="module")
def bracket_model():
    return model_of(bracket())


def truth(model: ShapeModel, pose: Pose) -> np.ndarray:
    return pose.apply((model.ref - C0)[None])[0]


def angle_err(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def check(model, pose, m, *, px=0.05, deg=0.1, scale=0.003):
    t = truth(model, pose)
    assert np.hypot(m.x - t[0], m.y - t[1]) < px
    if deg is not None:
        assert angle_err(m.angle_deg, pose.angle_deg) < deg
    assert abs(m.scale_x / pose.scale_x - 1) < scale
    assert abs(m.scale_y / pose.scale_y - 1) < scale


# ---- the template ----------------------------------------------------------------------


def test_model_edge_points_lie_on_the_true_contour(bracket_model):
    """Sub-pixel contour of an exact-coverage mask: every edge point within 0.08 px of the
    polygon it came from (distance computed independently, point to segment); the worst
    are on the small hole, where smoothing the mask pulls the iso-line in by ~sigma^2 / 2r."""
    pts = bracket_model.points + bracket_model.ref - C0
    d = np.full(len(pts), np.inf)
    for poly in bracket().contours:
        a, b = poly, np.roll(poly, -1, axis=0)
        ab = b - a
        t = np.clip(np.einsum("nkd,kd->nk", pts[:, None] - a[None], ab) / (ab * ab).sum(1), 0, 1)
        q = a[None] + t[..., None] * ab[None]
        d = np.minimum(d, np.linalg.norm(pts[:, None] - q, axis=2).min(1))
    assert d.max() < 0.08 and np.median(d) < 0.01


def test_reference_point_is_the_mask_centroid(keyed):
    cov = coverage(keyed_ring(), Pose(*C0), (260, 250))
    m = cv2.moments(cov)
    assert np.allclose(keyed.ref, [m["m10"] / m["m00"], m["m01"] / m["m00"]])


def test_symmetric_template_rotation_is_unobservable(plain, keyed, bracket_model):
    assert not plain.rotation_observable
    assert keyed.rotation_observable and keyed.rotation_weak
    assert bracket_model.rotation_observable and not bracket_model.rotation_weak


# ---- poses -----------------------------------------------------------------------------


@pytest.mark.parametrize("dx, dy", [(0.0, 0.0), (0.25, 0.5), (0.5, 0.75), (0.37, 0.13)])
def test_sub_pixel_centres(keyed, dx, dy):
    pose = Pose(300.0 + dx, 230.0 + dy, 17.0, 1.0, 1.0)
    (m,) = keyed.find(render(keyed_ring(), pose, seed=1))
    check(keyed, pose, m, px=0.03)


@pytest.mark.parametrize("angle", [33.0, -33.0, 141.5, -141.5])
def test_both_angle_signs(bracket_model, angle):
    """Positive angles turn +x toward +y (y down), as R acting on pixel coordinates."""
    pose = Pose(330.4, 250.7, angle, 1.0, 1.0)
    (m,) = bracket_model.find(render(bracket(), pose, seed=2))
    check(bracket_model, pose, m)
    assert np.sign(m.angle_deg) == np.sign(angle)


@pytest.mark.parametrize("sx, sy", [(1.12, 0.88), (0.87, 1.09)])
def test_anisotropic_scale(bracket_model, keyed, sx, sy):
    for model, shape in ((bracket_model, bracket()), (keyed, keyed_ring())):
        pose = Pose(310.2, 240.6, -62.0, sx, sy)
        (m,) = model.find(render(shape, pose, seed=3))
        check(model, pose, m)


def test_ring_keyed_by_a_tab():
    shape = keyed_ring(kind="tab")
    model = model_of(shape)
    assert model.rotation_observable and model.rotation_weak
    pose = Pose(330.8, 250.1, -97.0, 0.92, 1.04)
    (m,) = model.find(render(shape, pose, lighting=Lighting(gradient=0.6), seed=19))
    check(model, pose, m)


def test_contour_is_the_template_carried_by_the_pose(bracket_model):
    pose = Pose(300.0, 250.0, 25.0, 1.1, 0.95)
    (m,) = bracket_model.find(render(bracket(), pose, seed=4))
    outer = m.contour[0]
    expect = pose.apply(bracket_model.contours[0][0] + bracket_model.ref - C0)
    assert np.abs(outer - expect).max() < 0.1


def test_symmetric_ring_reports_no_angle_but_its_ellipse(plain):
    """A ring's rotation is unobservable (angle_deg None); an anisotropic view of it is an
    ellipse, reported as R(axis_angle) diag(scale_x, scale_y) with the axis angle in
    (-45, 45] deg, compared with the true ellipse's axes (closed form for this pose)."""
    pose = Pose(320.3, 241.1, 0.0, 1.07, 0.93)
    (m,) = plain.find(render(ring(), pose, seed=5))
    assert m.angle_deg is None and abs(m.axis_angle_deg) < 0.2
    check(plain, pose, m, deg=None)
    # the circle under R(120 deg) diag(1.1, 0.9) is the ellipse with its long axis at
    # 120 deg, i.e. axes (0.9 along 30 deg, 1.1 along 120 deg)
    pose = Pose(300.7, 230.2, 120.0, 1.1, 0.9)
    (m,) = plain.find(render(ring(), pose, seed=5))
    assert m.angle_deg is None
    assert abs(m.axis_angle_deg - 30.0) < 0.2
    assert m.scale_x == pytest.approx(0.9, rel=0.003) and m.scale_y == pytest.approx(1.1, rel=0.003)
    t = truth(plain, pose)
    assert np.hypot(m.x - t[0], m.y - t[1]) < 0.05


# ---- polarity and scores ---------------------------------------------------------------


def test_polarity(keyed):
    pose = Pose(310.0, 250.0, 75.0, 1.0, 1.0)
    dark_on_bright = render(keyed_ring(), pose, lighting=Lighting(invert=True), seed=6)
    assert keyed.find(dark_on_bright, polarity="same") == []
    for polarity in ("any", "global"):
        (m,) = keyed.find(dark_on_bright, polarity=polarity)
        check(keyed, pose, m)
        assert m.score > 0.95
    (m,) = keyed.find(render(keyed_ring(), pose, seed=6), polarity="same")
    check(keyed, pose, m)


def test_score_is_one_for_a_perfect_match_and_nothing_below_min_score(bracket_model):
    pose = Pose(320.0, 240.0, 10.0, 1.0, 1.0)
    img = render(bracket(), pose, lighting=Lighting(noise_sigma=0.0))
    (m,) = bracket_model.find(img)
    assert 0.99 < m.score <= 1.0
    blank = render(bracket(), Pose(-500.0, -500.0), lighting=Lighting(noise_sigma=6.0))
    assert bracket_model.find(blank, min_score=0.5) == []
    occluded = render(bracket(), pose, lighting=Lighting(occlusion=0.25), seed=7)
    (m,) = bracket_model.find(occluded, min_score=0.5)
    assert bracket_model.find(occluded, min_score=min(1.0, m.score + 0.02)) == []


def test_max_matches_returns_distinct_objects_best_first(keyed):
    a, b = Pose(170.0, 150.0, 20.0), Pose(460.0, 320.0, -100.0)
    img = np.minimum(render(keyed_ring(), a, seed=8), 255)
    other = render(keyed_ring(), b, seed=9)
    disc = Shape("disc", ring(85.0, 1.0).contours[:1])
    img = np.where(coverage(disc, b, (640, 480)) > 0, other, img).astype(np.uint8)
    ms = keyed.find(img, max_matches=3)
    assert len(ms) == 2 and ms[0].score >= ms[1].score
    found = sorted(ms, key=lambda m: m.x)
    check(keyed, a, found[0])
    check(keyed, b, found[1])


# ---- conditions ------------------------------------------------------------------------


def test_occluded_quarter_and_dark_exposure_within_one_px(keyed):
    pose = Pose(300.6, 260.2, -40.0, 1.05, 0.95)
    for light in (Lighting(occlusion=0.25), Lighting(exposure=0.2)):
        (m,) = keyed.find(render(keyed_ring(), pose, lighting=light, seed=10), min_score=0.5)
        t = truth(keyed, pose)
        assert np.hypot(m.x - t[0], m.y - t[1]) < 1.0


def test_rgb_input_and_lighting_gradient(keyed):
    pose = Pose(280.3, 210.8, 160.0, 0.9, 0.9)
    img = render(keyed_ring(), pose, lighting=Lighting(gradient=0.8), rgb=True, seed=11)
    (m,) = keyed.find(img)
    check(keyed, pose, m)


def test_tracking_follows_a_moving_template(bracket_model):
    pose = Pose(250.0, 200.0, 30.0, 1.0, 1.0)
    (prev,) = bracket_model.find(render(bracket(), pose, seed=12))
    for k in range(4):
        pose = Pose(pose.x + 6.5, pose.y + 3.2, pose.angle_deg - 2.0, 1.0 + 0.01 * k, 1.0)
        (prev,) = bracket_model.track(render(bracket(), pose, seed=13 + k), prev)
        check(bracket_model, pose, prev)


def test_tracking_window_excludes_a_far_object(bracket_model):
    (prev,) = bracket_model.find(render(bracket(), Pose(200.0, 200.0, 0.0), seed=14))
    far = render(bracket(), Pose(450.0, 300.0, 0.0), seed=15)
    assert bracket_model.track(far, prev, window_px=20.0) == []


# ---- the region and its moments --------------------------------------------------------


def test_polygon_moments_match_opencv_and_the_raster():
    rng = np.random.default_rng(0)
    a = np.sort(rng.uniform(0, 2 * np.pi, 9))
    poly = np.column_stack([100 + 40 * np.cos(a), 90 + 30 * np.sin(a)])
    ours = polygon_moments(poly, 3)
    cv = cv2.moments(poly.astype(np.float64).reshape(-1, 1, 2).astype(np.float32))
    for (p, q), v in ours.items():
        assert v == pytest.approx(cv[f"m{p}{q}"], rel=1e-5)
    ras = cv2.moments(coverage(Shape("p", (poly - [100, 90],)), Pose(100, 90), (200, 200)))
    assert ours[(1, 0)] / ours[(0, 0)] == pytest.approx(ras["m10"] / ras["m00"], abs=1e-3)


def test_matched_ring_region_has_the_true_moments(keyed):
    shape = keyed_ring()
    pose = Pose(320.0, 240.0, 50.0, 1.08, 0.94)
    (m,) = keyed.find(render(shape, pose, seed=16))
    true = Region((pose.apply(shape.contours[0]),), (pose.apply(shape.contours[1]),))
    assert len(m.region.outer) == 1 and len(m.region.holes) == 1
    assert m.region.area == pytest.approx(true.area, rel=1e-3)
    assert np.hypot(*(m.region.centroid - true.centroid)) < 0.03


# ---- from an image, bad input ----------------------------------------------------------


def test_model_from_image_matches_another_view():
    shape = keyed_ring()
    tpl = render(shape, Pose(*C0), size=(260, 250), rgb=True, seed=17)
    mask = coverage(shape, Pose(*C0), (260, 250)) > 0.5
    model = ShapeModel.from_image(tpl, mask)
    pose = Pose(350.2, 220.4, -120.0, 1.1, 1.1)
    (m,) = model.find(render(shape, pose, rgb=True, seed=18), polarity="same")
    check(model, pose, m, px=0.1, deg=0.2)


def test_bad_input_is_rejected_clearly(keyed):
    with pytest.raises(ShapeMatchError, match="uint8"):
        keyed.find(np.zeros((480, 640), np.float32))
    with pytest.raises(ShapeMatchError, match="polarity"):
        keyed.find(np.zeros((480, 640), np.uint8), polarity="inverse")
    with pytest.raises(ShapeMatchError, match="empty"):
        ShapeModel.from_mask(np.zeros((50, 50), bool))
    with pytest.raises(ShapeMatchError, match="scale_range"):
        model_of(ring(), scale_range=(1.2, 0.8))


# ---- the benchmark's --renders folder ---------------------------------------------------


def test_bench_reads_a_renders_folder(tmp_path: Path):
    """The MuJoCo-port path of benchmarks/match_bench.py (benchmarks/match_renders.py), on
    a folder of synthetic renders in port_renders.py's layout: per regime and source."""
    spec = importlib.util.spec_from_file_location(
        "match_renders", Path(__file__).parents[2] / "benchmarks" / "match_renders.py"
    )
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    shape = keyed_ring()
    cv2.imwrite(str(tmp_path / "tm.png"), np.round(255 * coverage(shape, Pose(*C0), (260, 250))))
    frames = []
    for k, pose in enumerate([Pose(300.0, 240.0, 30.0), Pose(330.5, 250.2, -60.0, 1.1, 0.9)]):
        img = render(shape, pose, lighting=Lighting(exposure=0.3), rgb=True, seed=k)
        cv2.imwrite(str(tmp_path / f"f{k}.png"), img[:, :, ::-1])
        cv2.imwrite(str(tmp_path / f"m{k}.png"), np.round(255 * coverage(shape, pose, (640, 480))))
        outer, hole = (pose.apply(c).tolist() for c in shape.contours)
        frames.append(
            {"image": f"f{k}.png", "regime": "dark", "seed": k, "x": pose.x, "y": pose.y,
             "angle_deg": pose.angle_deg, "region": {"outer": [outer], "holes": [hole]},
             "masks": {"threshold": f"m{k}.png"}}
        )  # fmt: skip
    spec_json = {
        "template": {"masks": {"threshold": "tm.png"}, "ref": list(C0)},
        "min_score": 0.7, "frames": frames,
    }  # fmt: skip
    (tmp_path / "truth.json").write_text(json.dumps(spec_json))
    res = bench.renders(tmp_path)["dark"]["threshold"]
    assert res["frames"] == 2 and res["within_1px_pct"] == 100.0 and res["errors"] == 0
    assert res["angle_deg"]["max"] < 0.2
    assert res["centroid_px"]["matched"]["max"] < 0.1  # the exact masks: both close
    assert res["centroid_px"]["raw"]["max"] < 0.1


def test_eq2_score_on_a_ramp_has_its_closed_form(plain):
    """On a linear ramp every gradient points the same way, so over a ring's normals
    (uniform in angle) eq. 2 is the mean of cos: 0 signed, 2/pi with |cos| ("any")."""
    from qpservo.perception.shape_match.pyramid import build_pyramid, score
    from qpservo.perception.shape_match.refine import carry

    yy, xx = np.mgrid[0:480, 0:640].astype(np.float32)
    ramp = (0.2 * xx + 0.1 * yy).astype(np.float32)
    (level,) = build_pyramid(ramp, 1, min_contrast=0.01)
    q, m = carry(np.array([320.0, 240.0, 0.3, 1.0, 1.0]), plain.points, plain.normals)
    assert abs(score(level, q, m, "same")) < 0.01
    assert score(level, q, m, "any") == pytest.approx(2 / np.pi, abs=0.01)
    # and the cosine itself: a template whose normals all point along the ramp scores 1
    along = np.tile(np.array([[2.0, 1.0]]) / np.sqrt(5.0), (len(q), 1))
    assert score(level, q, along, "same") == pytest.approx(1.0, abs=1e-4)


def test_per_axis_scale_ranges(bracket_model):
    pose = Pose(300.0, 260.0, -20.0, 0.95, 1.1)
    img = render(bracket(), pose, seed=20)
    (m,) = bracket_model.find(img, scale_range=((0.9, 1.0), (1.05, 1.15)))
    check(bracket_model, pose, m)
    with pytest.raises(ShapeMatchError, match="scale_range"):
        bracket_model.find(img, scale_range=((1.0, 0.9), (1.05, 1.15)))
