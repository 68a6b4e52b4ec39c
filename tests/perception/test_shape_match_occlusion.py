"""Matching the refuelling port through the hose (issue 16's occluder regime), on masks
of real MuJoCo renders (benchmarks/port_renders.py, seeds 1015 and 1016 of the occluder
regime, stored in tests/perception/data with their projected truth), and tracking's
refined first try against the window search it falls back on."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from qpservo.perception.shape_match import ShapeModel
from qpservo.testing.shapes import Pose, bracket, coverage, keyed_ring, render

DATA = Path(__file__).parent / "data"
TAUGHT_CENTRE = np.array([319.5, 239.5])  # the port centre's image in the taught view [px]
WIDE = (0.6, 1.7)  # the port chain's cold-search scale range


def _mask(name: str) -> np.ndarray:
    img = cv2.imread(str(DATA / name), cv2.IMREAD_GRAYSCALE)
    assert img is not None, name
    return img


@pytest.fixture(scope="module")
def taught() -> ShapeModel:
    """The chain's template from the taught view's threshold mask: one scale (a near-frontal
    planar port, its tilt left to the homography)."""
    return ShapeModel.from_mask(_mask("port_taught_threshold.png"), scale_range=WIDE,
                                anisotropic=False)  # fmt: skip


@pytest.mark.parametrize(
    ("frame", "centre"),
    [  # the hose across the ring: the U-Net's mask (hose partly labelled port), and the
        # threshold mask (the ring cut in two); the free ellipse fit put them 6.6 / 1.3 px off
        ("port_hose_1015_unet.png", (332.975, 256.113)),
        ("port_hose_1016_threshold.png", (245.157, 196.069)),
    ],
)
def test_the_port_under_the_hose_matches_within_a_pixel(taught, frame, centre):
    (m,) = taught.find(_mask(frame), min_score=0.6)
    p = m.apply((TAUGHT_CENTRE - taught.ref)[None])[0]
    assert np.hypot(*(p - centre)) < 1.0, f"{frame}: {np.hypot(*(p - centre)):.2f} px off"
    assert m.scale_x == m.scale_y  # one scale: the model is isotropic


def test_an_isotropic_model_reports_one_scale_and_needs_it():
    """anisotropic=False: the matched scale is one number, and a part scaled 1.15 x 0.85 is
    not matched as well as by the anisotropic model (it is not what the model describes)."""
    shape = keyed_ring()
    cov = coverage(shape, Pose(130.0, 125.0), (260, 250))
    iso = ShapeModel.from_mask(cov, anisotropic=False)
    aniso = ShapeModel.from_mask(cov)
    img = render(shape, Pose(320.0, 240.0, 40.0, 1.15, 0.85), seed=3)
    (a,) = aniso.find(img, min_score=0.5)
    found = iso.find(img, min_score=0.5)
    assert a.score > 0.9
    assert not found or (found[0].scale_x == found[0].scale_y and found[0].score < a.score - 0.1)


def _sequence(shape, poses):
    return [render(shape, Pose(*p), seed=20 + k) for k, p in enumerate(poses)]


def test_tracking_refines_the_previous_pose_as_the_window_search_does():
    """track()'s first try (the previous pose refined down the pyramid) lands where the
    window search lands, frame after frame."""
    shape = bracket()
    model = ShapeModel.from_mask(coverage(shape, Pose(130.0, 125.0), (260, 250)))
    poses = [(260.0 + 3 * k, 200.0 + 2 * k, 10.0 + 1.5 * k, 0.95, 1.05) for k in range(6)]
    frames = _sequence(shape, poses)
    (prev,) = model.find(frames[0])
    for img, pose in zip(frames[1:], poses[1:], strict=True):
        (t,) = model.track(img, prev)
        rng = (prev.angle_deg - 6.0, prev.angle_deg + 6.0)
        roi = (prev.x - 24.0, prev.y - 24.0, 49.0, 49.0)
        (w,) = model.find(img, roi=roi, angle_range_deg=rng, levels=3,
                          scale_range=((0.91, 0.99), (1.01, 1.09)))  # fmt: skip
        assert np.hypot(t.x - w.x, t.y - w.y) < 0.02 and abs(t.angle_deg - w.angle_deg) < 0.02
        assert abs(t.angle_deg - pose[2]) < 0.1
        prev = t


def test_tracking_falls_back_to_the_window_search_after_a_jump():
    """A 22 px jump is past the refinement's basin (its first try finds nothing) but inside
    the window, which the search then finds; one past the window is not matched at all."""
    shape = bracket()
    model = ShapeModel.from_mask(coverage(shape, Pose(130.0, 125.0), (260, 250)))
    (prev,) = model.find(render(shape, Pose(300.0, 240.0, 20.0), seed=1))
    jumped = Pose(322.0, 240.0, 20.0)
    img = render(shape, jumped, seed=2)
    window = {"roi": (prev.x - 24, prev.y - 24, 49, 49), "scale_range": (0.96, 1.04), "levels": 3}
    assert model._refined(img, prev, prev.angle_deg, 24.0, (14.0, 26.0), window, {}) == []
    (m,) = model.track(img, prev)
    truth = jumped.apply((model.ref - np.array([130.0, 125.0]))[None])[0]
    assert np.hypot(m.x - truth[0], m.y - truth[1]) < 0.1
    assert abs(m.angle_deg - 20.0) < 0.1
    far = render(shape, Pose(420.0, 320.0, 20.0), seed=3)
    assert model.track(far, prev, window_px=20.0) == []
