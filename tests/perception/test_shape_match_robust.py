"""Shape matching's failure modes on synthetic masks with known poses: half-covered rings
(never an exception, a cut ring never collapses onto the cut), a ring with a separate hinge
block at the port chain's wide scale range (the outer edge must not fit the inner one)."""

from __future__ import annotations

import numpy as np
import pytest

from qpservo.perception.shape_match import ShapeModel
from qpservo.perception.shape_match.refine import gauss_newton_step
from qpservo.testing.shapes import Pose, coverage, hinged_ring, keyed_ring, ring

C0 = (130.0, 125.0)
WIDE = (0.6, 1.7)  # the port chain's cold-search scale range (depth 10-25 cm)


def model_of(shape, **kw) -> ShapeModel:
    return ShapeModel.from_mask(coverage(shape, Pose(*C0), (260, 250)), **kw)


def cut_mask(shape, pose: Pose, theta: float, offset_px: float) -> np.ndarray:
    """The shape's mask (uint8 0-255) with the half-plane (p - t) . (cos, sin) <= offset
    removed: a ring cut by a straight occluder edge."""
    cov = coverage(shape, pose, (640, 480))
    yy, xx = np.mgrid[0:480, 0:640]
    keep = (xx - pose.x) * np.cos(theta) + (yy - pose.y) * np.sin(theta) > offset_px
    return np.round(255 * cov * keep).astype(np.uint8)


def true_ref(model: ShapeModel, pose: Pose) -> np.ndarray:
    return pose.apply((model.ref - np.array(C0))[None])[0]


@pytest.mark.parametrize(
    ("shape", "pose", "theta", "offset"),
    [  # the first raised LinAlgError (singular matrix), the second collapsed onto the cut
        (keyed_ring(), Pose(347.69, 219.06, 179.0, 1.2885), 4.3074, 12.04),
        (ring(), Pose(247.88, 319.58, -48.56, 0.7633), 3.9528, 25.63),
    ],
)
def test_a_cut_ring_is_a_clean_match_or_miss(shape, pose, theta, offset):
    model = model_of(shape, scale_range=WIDE)
    for m in model.find(cut_mask(shape, pose, theta, offset), min_score=0.3):
        assert WIDE[0] - 0.03 <= min(m.scale_x, m.scale_y)
        assert max(m.scale_x, m.scale_y) <= WIDE[1] + 0.03
        assert np.hypot(*(np.array([m.x, m.y]) - true_ref(model, pose))) < 2.0


def test_half_covered_rings_never_raise():
    """Cut lines through and beside the centre, both rings: no exception; whatever scores
    the chain's 0.7 is within 1 px of the truth."""
    rng = np.random.default_rng(7)
    for shape in (ring(), keyed_ring()):
        model = model_of(shape, scale_range=WIDE)
        for _ in range(8):
            pose = Pose(*rng.uniform([220, 170], [420, 310]), rng.uniform(-180, 180),
                        *rng.uniform(0.75, 1.25, 2))  # fmt: skip
            img = cut_mask(shape, pose, rng.uniform(0, 2 * np.pi), rng.uniform(-30, 30))
            for m in model.find(img, min_score=0.3):
                err = np.hypot(*(np.array([m.x, m.y]) - true_ref(model, pose)))
                assert m.score < 0.7 or err < 1.0, f"{shape.name} {pose}: {err:.2f} px"


@pytest.mark.parametrize("angle", [-150.0, -41.5, 113.0])
def test_hinged_ring_at_the_chain_scale_range(angle):
    """The refuelling port's top face (a ring, a separate hinge block: 6 % of the edge)
    matched to its mask over scales 0.6-1.7 with polarity "any": on the top level the
    thin ring's two edges are a scale cell apart, so a one-cell-off candidate used to fit
    the template's outer edge to the ring's inner edge (a port render: scale 0.73 for
    1.14), and on these masks nothing was found at scales 0.65-0.73."""
    shape = hinged_ring()
    model = model_of(shape, scale_range=WIDE)
    assert model.rotation_weak and model.round_contours
    for s in (0.69, 0.73, 1.0, 1.14):
        pose = Pose(321.3, 243.7, angle, s, s * 1.01)
        (m,) = model.find(np.round(255 * coverage(shape, pose, (640, 480))).astype(np.uint8))
        assert np.hypot(*(np.array([m.x, m.y]) - true_ref(model, pose))) < 0.1
        assert abs((m.angle_deg - angle + 180) % 360 - 180) < 0.3
        assert abs(m.scale_x / s - 1) < 0.005 and abs(m.scale_y / (1.01 * s) - 1) < 0.005


def test_symmetry_centre_from_the_circles():
    """The ring's centre, not the centroid (pulled toward the hinge) nor where all the
    normals meet (the block's sides too): the hinged ring's centre is C0 exactly."""
    model = model_of(hinged_ring())
    np.testing.assert_allclose(model.ref + model.symmetry_centre, C0, atol=0.02)
    assert len(model.round_contours) == 2  # outer and inner circle; the block is not round


def test_gauss_newton_step_refuses_what_the_points_cannot_determine():
    j = np.column_stack([np.ones(20), np.zeros(20)])  # nothing constrains the second unknown
    assert gauss_newton_step(j, np.zeros(20), np.ones(20), np.zeros((2, 2))) is None
    d = gauss_newton_step(j, np.ones(20), np.ones(20), np.zeros((2, 2)))  # rank-deficient:
    np.testing.assert_allclose(d, [1, 0], atol=1e-6)  # the free unknown stays where it is
    assert gauss_newton_step(j, np.ones(20), np.full(20, np.nan), np.zeros((2, 2))) is None
    j[:, 1] = np.linspace(-1, 1, 20)
    d = gauss_newton_step(j, np.ones(20), 2 + 3 * j[:, 1], np.zeros((2, 2)))
    np.testing.assert_allclose(d, [2, 3], atol=1e-6)


def test_perspective_view_is_fitted_by_a_homography():
    """A tilted view of the hinged ring (a true homography): the match's homography puts
    the template's points where the view has them (< 0.1 px after its two iterations, for
    a perspective three times the port renders'), the affine pose alone cannot (> 0.2 px;
    the port renders at 5 deg of tilt: ~0.3 px)."""
    from qpservo.perception.shape_match.perspective import apply_homography

    shape = hinged_ring()
    model = model_of(shape, scale_range=WIDE)
    h = np.array([[1.05, -0.2, 330.0], [0.22, 1.02, 250.0], [6e-4, -4e-4, 1.0]])
    shifted = [c - (model.ref - np.array(C0)) for c in shape.contours]  # rel. ref
    view = type(shape)("tilted", tuple(apply_homography(h, c) for c in shifted))
    img = np.round(255 * coverage(view, Pose(0.0, 0.0), (640, 480))).astype(np.uint8)
    probe = np.vstack([c[::40] for c in shifted])
    (m,) = model.find(img)
    assert m.homography is not None
    assert np.max(np.hypot(*(m.apply(probe) - apply_homography(h, probe)).T)) < 0.1
    np.testing.assert_allclose([m.x, m.y], apply_homography(h, np.zeros((1, 2)))[0], atol=0.1)
    (a,) = model.find(img, perspective=False)
    assert a.homography is None
    assert np.max(np.hypot(*(a.apply(probe) - apply_homography(h, probe)).T)) > 0.2


@pytest.mark.parametrize("binary", [False, True])
def test_template_region_has_the_masks_moments(binary):
    """The region a match carries is the template mask's own (the unsmoothed iso-line):
    area and centroid of the template's polygons against the mask's raw moments, for a
    soft coverage mask and a binary one (whose staircase the iso-line cuts: 0.34 %)."""
    import cv2

    from qpservo.perception.shape_match import Region

    cov = coverage(hinged_ring(), Pose(*C0, 17.0), (260, 250))
    mask = (cov > 0.5).astype(np.float32) if binary else cov
    model = ShapeModel.from_mask(mask)
    outer = tuple(c for c, hole in model.contours if not hole)
    holes = tuple(c for c, hole in model.contours if hole)
    m = Region(outer, holes).moments(1)
    mm = cv2.moments(mask.astype(np.float64))
    assert abs(m[(0, 0)] / mm["m00"] - 1) < (5e-3 if binary else 2e-3)  # 0.34 / 0.10 %
    centroid = np.array([m[(1, 0)], m[(0, 1)]]) / m[(0, 0)] + model.ref
    np.testing.assert_allclose(centroid, [mm["m10"] / mm["m00"], mm["m01"] / mm["m00"]], atol=0.05)


def test_a_hidden_key_leaves_the_angle_unobserved():
    """The hinge under an occluder: the ring still gives the position, but the angle is
    not seen (angle_deg None, key_score low), not a confident guess; visible: both."""
    shape = hinged_ring()
    model = model_of(shape, scale_range=WIDE)
    pose = Pose(300.0, 250.0, 40.0, 1.05, 1.05)
    cov = coverage(shape, pose, (640, 480))
    (seen,) = model.find(np.round(255 * cov).astype(np.uint8))
    assert seen.angle_deg is not None and seen.key_score > 0.95
    block = coverage(type(shape)("b", (shape.contours[2],)), pose, (640, 480))
    (hid,) = model.find(np.round(255 * (cov - block)).clip(0, 255).astype(np.uint8))
    assert hid.angle_deg is None and hid.key_score < 0.5
    centre = model.symmetry_centre[None]  # the ring's centre is seen either way
    np.testing.assert_allclose(hid.apply(centre), seen.apply(centre), atol=0.1)


def test_tracking_keeps_the_angle_while_the_key_is_hidden():
    """Once the hinge is covered the angle is not seen, but tracking carries the last
    pose's angle (its window), so the carried region stays put instead of turning to
    whatever angle the ring alone happens to score best at."""
    shape = hinged_ring()
    model = model_of(shape, scale_range=WIDE)
    pose = Pose(300.0, 250.0, 40.0, 1.05, 1.05)
    cov = coverage(shape, pose, (640, 480))
    (seen,) = model.find(np.round(255 * cov).astype(np.uint8))
    block = coverage(type(shape)("b", (shape.contours[2],)), pose, (640, 480))
    img = np.round(255 * (cov - block)).clip(0, 255).astype(np.uint8)
    (hid,) = model.track(img, seen)
    assert hid.angle_deg is None and abs(hid.axis_angle_deg - 40.0) < 1.0
    (again,) = model.track(img, hid)  # and from the hidden-key match on
    assert again.angle_deg is None and abs(again.axis_angle_deg - 40.0) < 1.0
