"""Semantic points against the true projections of the synthetic renderer."""

import cv2
import numpy as np
import pytest

from qpservo.perception.segmentation import segment
from qpservo.perception.semantic import (
    HolePlane,
    SemanticError,
    diagonals_intersection,
    hole_plane,
    hole_points,
    peg_points,
)
from qpservo.settings import PerceptionSettings
from qpservo.testing.synth import LEFT, RIGHT, Scene, render

S = PerceptionSettings()


def measure(scene, cam):
    img, exact, truth = render(scene, cam)
    seg = segment(img, S)
    q = hole_plane(seg["hole"].inner[0], scene.shape)
    peg = peg_points(seg["peg"].outer, scene.shape, plane=q, image_size=(640, 480))
    hole = hole_points(
        seg["hole"].inner, scene.shape, occluder=seg["peg"].mask, mask=seg["hole"].mask
    )
    return peg, hole, truth


@pytest.mark.parametrize("shape", ["cylinder", "square", "hexagon"])
def test_semantic_points_near_true_projections(shape):
    errs = []
    for yaw in (0.0, 0.35, 0.7):
        for cam in (LEFT, RIGHT):
            peg, hole, truth = measure(Scene(shape=shape, peg_yaw=yaw, hole_yaw=yaw / 2), cam)
            errs.append(
                (
                    np.hypot(*(peg["peg_bottom_center"] - truth["peg"])),
                    np.hypot(*(hole["hole_top_center"] - truth["hole"])),
                )
            )
    e = np.array(errs)
    assert e[:, 1].max() < 0.6, e[:, 1]  # hole: centroid / diagonals of the opening
    # peg: measured worst case on these synthetic views is a square seen face-on (4.3 px);
    # the simulator's figures are in benchmarks/perception_bench.py
    assert np.median(e[:, 0]) < 1.0 and e[:, 0].max() < 5.0, e[:, 0]


def test_diagonals_meet_at_the_projected_centre():
    # a square's image under a homography: diagonals meet at the image of its centre
    h = np.array([[1.2, 0.1, 300], [0.05, 0.7, 200], [1e-4, 8e-4, 1.0]])
    sq = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], float) * 40
    img = np.c_[sq, np.ones(4)] @ h.T
    img = img[:, :2] / img[:, 2:]
    c = h @ [0, 0, 1.0]
    assert np.allclose(diagonals_intersection(img), c[:2] / c[2], atol=1e-9)


def test_occluded_rim():
    # the peg low over the hole covers part of the far rim
    for shape in ("cylinder", "square"):
        sc = Scene(shape=shape, peg_xy=(0.0, 0.02), peg_bottom_z=0.06)
        img, exact, truth = render(sc, LEFT)
        seg = segment(img, S)
        kw = dict(occluder=seg["peg"].mask, mask=seg["hole"].mask)
        with pytest.raises(SemanticError, match="no inner contour"):
            hole_points(seg["hole"].inner, shape)  # the peg cuts the red ring
        if shape == "cylinder":
            hp = hole_points(seg["hole"].inner, shape, **kw)
            assert np.hypot(*(hp["hole_top_center"] - truth["hole"])) < 1.5
        else:
            with pytest.raises(SemanticError, match="occluded"):
                hole_points(seg["hole"].inner, shape, **kw)


def test_no_opening_is_a_clear_error():
    with pytest.raises(SemanticError, match="no inner contour"):
        hole_points([], "cylinder")


def test_a_blob_is_not_a_peg():
    c = np.array([[100 + 30 * np.cos(a), 100 + 30 * np.sin(a)] for a in np.linspace(0, 6.28, 200)])
    with pytest.raises(SemanticError):
        peg_points(c, "square")


def _dense_outline(poly: np.ndarray, step: float = 0.2) -> np.ndarray:
    """Points every ``step`` px along a closed polygon (K, 2): an ideal, exact contour."""
    out = []
    for p, q in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        n = max(2, int(np.ceil(np.hypot(*(q - p)) / step)))
        out.append(p + np.linspace(0, 1, n, endpoint=False)[:, None] * (q - p))
    return np.vstack(out)


@pytest.mark.parametrize("shape", ["square", "hexagon"])
@pytest.mark.parametrize("yaw", [0.0, 0.2, 0.45, 0.7])
def test_projective_bottom_face_fit_is_exact_on_ideal_outlines(shape, yaw):
    # outlines straight from the pinhole projection (no pixels): the homography of the
    # hole's plane and the fit of the peg's bottom polygon must reproduce the projection
    # of the bottom-face centre (the affine model, without the homography, is checked loosely)
    from qpservo.testing.synth import outline

    sc = Scene(shape=shape, peg_yaw=yaw, hole_yaw=yaw / 3, peg_size=0.03, peg_bottom_z=0.09)
    for cam in (LEFT, RIGHT):
        rim3 = np.column_stack(
            [
                outline(shape, sc.hole_size, sc.hole_yaw),
                np.full({"square": 4, "hexagon": 6}[shape], sc.fixture_h),
            ]
        )
        rim = _dense_outline(cam.project(rim3))
        plane = hole_plane(rim, shape)
        assert plane.homography is not None
        # the homography maps the opening's centre onto its projection
        hc = plane.homography @ [0, 0, 1.0]
        assert np.hypot(*(hc[:2] / hc[2] - cam.project(np.array([[0, 0, sc.fixture_h]]))[0])) < 0.02
        sec = outline(shape, sc.peg_size, sc.peg_yaw) + np.array(sc.peg_xy)
        bottom = np.column_stack([sec, np.full(len(sec), sc.peg_bottom_z)])
        prism = np.vstack([bottom, bottom + [0, 0, sc.peg_len]])
        hull = cv2.convexHull(cam.project(prism).astype(np.float32)).reshape(-1, 2)
        contour = _dense_outline(hull.astype(float))
        truth = cam.project(np.array([[*sc.peg_xy, sc.peg_bottom_z]]))[0]
        got = peg_points(contour, shape, plane=plane, image_size=(640, 480))
        assert np.hypot(*(got["peg_bottom_center"] - truth)) < 0.05, (cam, got, truth)
        affine = HolePlane(plane.conic, None)
        rough = peg_points(contour, shape, plane=affine, image_size=(640, 480))
        assert np.hypot(*(rough["peg_bottom_center"] - truth)) < 3.0
