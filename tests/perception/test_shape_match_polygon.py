"""The CAD-style template of ``match_bench.py --teach polygon`` (benchmarks/polygon_template.py):
a shape model taught from a keyed port's top-face polygons, checked against closed-form
areas, against the polygons' edges, and matched to a drawing of the polygons at a known pose."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from qpservo.testing.shapes import Pose, Shape, coverage

BENCH = Path(__file__).parents[2] / "benchmarks"
R_OUT, R_IN, N = 51.3, 33.3, 512  # the port's rings at the taught view [px], vertices each
HINGE = (56.4, 77.0, 12.8)  # hinge block: near edge, far edge, half width [px]
C0 = np.array([319.5, 239.5])


def _load(name: str):
    sys.path.insert(0, str(BENCH))
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def pt():
    return _load("polygon_template")


def _port(pose: Pose) -> dict:
    """The keyed port's region as truth.json writes it: outer circle and hinge block
    (outer boundaries, counter-clockwise), inner circle (a hole), at `pose`."""
    a = 2 * np.pi * np.arange(N) / N
    circle = np.c_[np.cos(a), np.sin(a)]
    x0, x1, w = HINGE
    block = np.array([[x0, -w], [x1, -w], [x1, w], [x0, w]])
    outer, inner, hinge = (pose.apply(c).tolist() for c in (R_OUT * circle, R_IN * circle, block))
    return {"outer": [outer, hinge], "holes": [inner]}


def _closed_form_area(scale: float = 1.0) -> float:
    """Regular N-gons' area (N/2) r^2 sin(2 pi / N) and the block's, [px^2]."""
    ngon = 0.5 * N * np.sin(2 * np.pi / N)
    x0, x1, w = HINGE
    return scale**2 * (ngon * (R_OUT**2 - R_IN**2) + (x1 - x0) * 2 * w)


def test_polygon_template_has_the_polygons_area_and_edges(pt):
    region = _port(Pose(*C0, 10.0))
    model = pt.polygon_model(region, (640, 480))
    region_area = pt.model_region(model).area
    assert region_area == pytest.approx(_closed_form_area(), rel=1e-9)
    chk = pt.construction_check(model, region)
    assert chk["polygon_area_px2"] == pytest.approx(_closed_form_area(), rel=1e-9)
    assert abs(chk["area_pct"]) < 1e-9 and chk["centroid_px"] < 1e-9
    assert chk["contours"] == (3, 3) and chk["paired_px"] < 0.03
    # the edge points the score uses (the smoothed iso-line of the drawing) lie on the
    # polygons: pulled in by ~sigma^2 / 2r on the circles, nowhere by more than 0.06 px
    assert chk["edge_px_median"] < 0.03 and chk["edge_px_max"] < 0.06
    holes = [h for _, h in model.contours]
    assert sum(holes) == 1  # the inner circle is the one hole
    inner = next(p for p, h in model.contours if h) + model.ref
    assert np.median(np.hypot(*(inner - np.mean(region["holes"][0], axis=0)).T)) == (
        pytest.approx(R_IN, abs=1e-6)
    )
    # the plain mask template of the same drawing: its region is the coverage's iso-line
    mask_model = pt.polygon_model(region, (640, 480), exact=False)
    assert abs(pt.construction_check(mask_model, region)["area_pct"]) < 0.5


def test_polygon_template_matched_to_a_drawing_gives_the_polygons_moments(pt):
    model = pt.polygon_model(_port(Pose(*C0)), (640, 480), scale_range=(0.8, 1.25))
    pose = Pose(301.3, 252.7, 37.0, 1.07, 1.07)
    img = np.round(255 * pt.polygon_coverage(_port(pose), (640, 480))).astype(np.uint8)
    (m,) = model.find(img, min_score=0.7)
    assert np.hypot(*(m.apply((C0 - model.ref)[None])[0] - [pose.x, pose.y])) < 0.05
    assert m.region.area == pytest.approx(_closed_form_area(1.07), rel=5e-4)
    truth = pt.region_of(_port(pose))
    assert np.hypot(*(m.region.centroid - truth.centroid)) < 0.05


def test_polygon_template_rejects_bad_regions(pt):
    with pytest.raises(ValueError, match="outer"):
        pt.region_of({"holes": []})
    with pytest.raises(ValueError, match=">= 3"):
        pt.region_of({"outer": [[[0.0, 0.0], [1.0, 0.0]]], "holes": []})


def test_bench_teach_polygon_on_a_renders_folder(tmp_path: Path):
    """``--teach polygon`` through the renders path: the taught view's polygons in
    truth.json give a ``threshold@poly`` source; without them the bench says how to add them."""
    bench = _load("match_renders")
    tpl_region = _port(Pose(*C0))
    cv2.imwrite(str(tmp_path / "tm.png"), np.round(255 * _cov(tpl_region)))
    frames = []
    for k, pose in enumerate([Pose(300.0, 240.0, 30.0, 1.05, 1.05), Pose(330.5, 250.2, -60.0)]):
        region = _port(pose)
        cv2.imwrite(str(tmp_path / f"m{k}.png"), np.round(255 * _cov(region)))
        frames.append(
            {"image": f"m{k}.png", "regime": "nominal", "seed": k, "x": pose.x, "y": pose.y,
             "angle_deg": pose.angle_deg, "region": region, "masks": {"threshold": f"m{k}.png"}}
        )  # fmt: skip
    spec: dict[str, Any] = {
        "template": {"masks": {"threshold": "tm.png"}, "ref": list(C0)}, "frames": frames
    }  # fmt: skip
    (tmp_path / "truth.json").write_text(json.dumps(spec))
    with pytest.raises(SystemExit, match="template-region-only"):
        bench.renders(tmp_path, teach="polygon")
    spec["template"]["region"] = tpl_region
    (tmp_path / "truth.json").write_text(json.dumps(spec))
    res = bench.renders(tmp_path, teach="polygon", anisotropic=False)["nominal"]
    assert set(res) == {"threshold", "threshold@poly"}
    s = res["threshold@poly"]
    assert s["within_1px_pct"] == 100.0 and s["angle_deg"]["max"] < 0.2
    assert s["area_pct"]["matched"]["max"] < 0.1  # the polygon template: the polygons' area
    assert s["orient_deg"]["matched"]["max"] < 0.2 and s["centroid_px"]["matched"]["max"] < 0.05


def _cov(region: dict) -> np.ndarray:
    polys = [np.asarray(c) for c in (*region["outer"], *region["holes"])]
    return coverage(Shape("port", tuple(polys)), Pose(0.0, 0.0), (640, 480))


@pytest.mark.parametrize(
    "shape, angle",
    [("disc", 0.0), ("ring", 0.0), ("square", 17.0), ("keyed", 33.0)],
)
def test_a_mask_template_s_region_has_the_mask_s_area(shape, angle):
    """The region boundary of a mask template (``mask_contours``) has the mask's own area:
    the 0.5 iso-line of the bilinear coverage alone lies outside a curved boundary (a
    ring's polygon +0.14 %), which every matched region's area would carry."""
    from qpservo.perception.shape_match.contour import mask_contours
    from qpservo.testing.shapes import Shape, _circle, keyed_ring, ring

    sq = np.array([[-30, -30], [30, -30], [30, 30], [-30, 30]], float)
    shapes = {
        "disc": Shape("disc", (_circle(50, 720),)),
        "ring": ring(50, 30),
        "square": Shape("square", (sq,)),
        "keyed": keyed_ring(),
    }
    cov = coverage(shapes[shape], Pose(320.3, 240.7, angle), (640, 480))
    cs = mask_contours(cov)

    def area(p):
        return 0.5 * abs(
            np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(p[:, 1], np.roll(p[:, 0], -1))
        )

    region = sum(area(c.boundary) * (-1 if c.hole else 1) for c in cs)
    assert region == pytest.approx(float(cov.sum()), rel=5e-5)
