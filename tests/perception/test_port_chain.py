"""The eye-in-hand perception chain on MuJoCo renders of the keyed port: the matched
region against the true one (nominal, and with the hose over part of the ring), cold
search -> tracking -> re-acquisition, rejected / lost frames never learned from, the
pluggable segmenter."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from qpservo.features import Moments  # noqa: E402
from qpservo.perception.port_chain import PortChain, make_segmenter  # noqa: E402
from qpservo.perception.port_segmentation import (  # noqa: E402
    ClassicalPortSegmenter,
    SegmentationFailed,
)
from qpservo.run.port_runner import with_overrides  # noqa: E402
from qpservo.task.eye_in_hand import EyeInHandTask  # noqa: E402

port_world = pytest.importorskip("sim.port_world")
SIZE = (320, 240)
BASE = EyeInHandTask.from_yaml("tasks/refuel_port.yaml")


def _world(lighting: str = "nominal", seed: int = 1):
    return port_world.PortWorld(
        with_overrides(BASE, (("scene.lighting", lighting),)), seed=seed, image_size=SIZE
    )


def _centroid_px(mask: np.ndarray) -> np.ndarray:
    m = Moments.from_mask(mask)
    return np.array([m.xg, m.yg])


def _obs_centroid_px(obs, K) -> np.ndarray:
    m = obs.moments
    return (K @ np.array([m.xg, m.yg, 1.0]))[:2]


@pytest.fixture(scope="module")
def nominal():
    with _world() as w:
        rgb_d, depth_d = w.desired_view()
        rgb, depth = w.capture_rgbd()
        yield w.intrinsics, (rgb_d, depth_d), (rgb, depth), w.region_mask()


def test_matched_region_is_the_true_region(nominal):
    K, (rgb_d, depth_d), (rgb, depth), truth = nominal
    chain = PortChain(ClassicalPortSegmenter(), features="matched")
    taught = chain.teach(rgb_d, depth_d, K)
    assert taught.status == "cold" and taught.observation is not None
    f = chain.observe(rgb, depth, K)
    assert f.status == "cold" and f.score is not None and f.score > 0.95
    assert f.contours and f.region is not None
    assert np.hypot(*(_obs_centroid_px(f.observation, K) - _centroid_px(truth))) < 0.5
    area_px = f.observation.moments.m00 * K[0, 0] * K[1, 1]
    assert abs(area_px / truth.sum() - 1.0) < 0.03
    assert chain.observe(rgb, depth, K).status == "tracked"


def test_matched_holds_where_the_mask_breaks_under_the_hose():
    """The hose over part of the ring: the threshold's ring component breaks (or its
    region loses the covered part); the matched region stays on the true region."""
    with _world("occluder") as w:
        K = w.intrinsics
        truth = w.region_mask()
        matched = PortChain(ClassicalPortSegmenter(), features="matched")
        masked = PortChain(ClassicalPortSegmenter(), features="mask")
        rgb_d, depth_d = w.desired_view()
        matched.teach(rgb_d, depth_d, K)
        masked.teach(rgb_d, depth_d, K)
        worst_matched, worst_mask, covered = 0.0, 0.0, 0
        for _ in range(75):
            w.tick()
            rgb, depth = w.capture_rgbd()
            fm, fk = matched.observe(rgb, depth, K), masked.observe(rgb, depth, K)
            hidden = (np.abs(rgb.astype(int) - _clean(w)).max(-1)[truth] > 60).mean()
            if hidden < 0.1:
                continue
            covered += 1
            if fm.observation is not None:
                e = np.hypot(*(_obs_centroid_px(fm.observation, K) - _centroid_px(truth)))
                worst_matched = max(worst_matched, e)
            if fk.observation is None:
                worst_mask = np.inf
            else:
                e = np.hypot(*(_obs_centroid_px(fk.observation, K) - _centroid_px(truth)))
                worst_mask = max(worst_mask, e)
    assert covered >= 3
    assert worst_matched < 1.0 < worst_mask


def _clean(w) -> np.ndarray:
    """The frame without the hose (rendered at the same configuration)."""
    rgb, _ = w.render_at(w.joint_positions())
    return rgb


def test_rejected_and_lost_frames_are_not_learned_from(nominal):
    K, (rgb_d, depth_d), (rgb, depth), _ = nominal
    chain = PortChain(ClassicalPortSegmenter(), features="matched")
    chain.teach(rgb_d, depth_d, K)
    good = chain.observe(rgb, depth, K)
    last = chain._last
    paint = np.empty_like(rgb)
    paint[:] = (140, 20, 25)
    lost = chain.observe(paint, depth, K)
    assert lost.status == "lost" and lost.observation is None and "steel" in lost.reason
    clutter = rgb.copy()
    clutter[:, :] = 200  # all steel: pixels, but no port shape in them
    rej = chain.observe(clutter, depth, K)
    assert rej.status in ("rejected", "lost") and rej.observation is None
    assert chain._last is last  # the tracking window stays at the last accepted match
    again = chain.observe(rgb, depth, K)
    assert again.status == "tracked"
    assert np.allclose(again.observation.moments.m00, good.observation.moments.m00, rtol=1e-3)


def test_weak_track_is_reacquired_by_a_cold_search():
    with _world(seed=2) as w:
        K = w.intrinsics
        chain = PortChain(ClassicalPortSegmenter(), features="matched")
        chain.teach(*w.desired_view(), K)
        assert chain.observe(*w.capture_rgbd(), K).status == "cold"
        far = w.T_wc_star.copy()
        far[:3, 3] += far[:3, :3] @ np.array([0.025, 0.02, 0.0])  # 60+ px off the window
        frame = chain.observe(*w.render_at(w.ik_camera(far)), K)
    assert frame.status == "reacquired" and frame.observation is not None


def test_teaching_without_a_port_is_an_error(nominal):
    K, _, (rgb, depth), _ = nominal
    paint = np.empty_like(rgb)
    paint[:] = (140, 20, 25)
    with pytest.raises(SegmentationFailed, match="taught view"):
        PortChain(ClassicalPortSegmenter(), features="matched").teach(paint, depth, K)
    with pytest.raises(ValueError, match="mask' or 'matched"):
        PortChain(ClassicalPortSegmenter(), features="contour")


def test_segmenter_is_pluggable():
    assert isinstance(make_segmenter(BASE), ClassicalPortSegmenter)
    from qpservo.perception.unet import FAMILY_MODELS, MODELS_DIR, ModelFileError, UNetSegmenter

    task = with_overrides(BASE, (("perception.segmenter", "unet"),))
    if (MODELS_DIR / f"{FAMILY_MODELS['port']}.onnx").is_file():
        assert isinstance(make_segmenter(task), UNetSegmenter)
    else:
        with pytest.raises(ModelFileError, match="port"):
            make_segmenter(task)


def test_the_mask_features_reject_a_hose_the_unet_takes_for_the_port(monkeypatch):
    """The U-Net labels part of the passing hose port (seed 1: the mask's centroid up to
    ~100 px off the port's without a gate): the mask features' jump gate rejects those
    frames (the robot holds still on them, and a long run of them is a safe stop), and the
    frames it accepts stay on the port."""
    import qpservo.perception.port_chain as pc

    task = with_overrides(BASE, (("scene.lighting", "occluder"), ("perception.segmenter", "unet")))

    def worst_and_rejected() -> tuple[float, int]:
        with port_world.PortWorld(task, seed=1, image_size=SIZE) as w:
            K, centre = w.intrinsics, _centroid_px(w.region_mask())
            chain = PortChain(make_segmenter(task), features="mask")
            chain.teach(*w.desired_view(), K)
            worst, rejected = 0.0, 0
            for _ in range(60):
                w.tick()
                f = chain.observe(*w.capture_rgbd(), K)
                if f.observation is None:
                    assert f.status == "rejected" and "taken for the port" in f.reason
                    rejected += 1
                else:
                    e = np.hypot(*(_obs_centroid_px(f.observation, K) - centre))
                    worst = max(worst, float(e))
        return worst, rejected

    worst, rejected = worst_and_rejected()
    assert rejected >= 20 and worst < 5.0, (worst, rejected)
    monkeypatch.setattr(pc, "MASK_AREA_JUMP", np.inf)
    monkeypatch.setattr(pc, "MASK_SHIFT_JUMP", np.inf)
    worst, rejected = worst_and_rejected()
    assert rejected == 0 and worst > 30.0, (worst, rejected)


def test_region_jump_by_area_and_by_centroid():
    """The gate's two tests on exact moments of discs: a 10 % larger disc passes, a 30 %
    larger one or one shifted by 0.3 of its size is rejected, saying which."""
    from qpservo.control.eye_in_hand import RegionObservation
    from qpservo.perception.port_chain import region_jump

    def disc(r: float, x: float = 0.0) -> RegionObservation:
        t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
        return RegionObservation.from_contours(
            [np.column_stack([x + r * np.cos(t), r * np.sin(t)])]
        )

    ref = disc(0.1)
    size = np.sqrt(np.pi) * 0.1
    assert region_jump(disc(0.1), None) is None
    assert region_jump(disc(0.1 * np.sqrt(1.1)), ref) is None
    assert region_jump(disc(0.1, x=0.2 * size), ref) is None
    assert "area changed 30%" in region_jump(disc(0.1 * np.sqrt(1.3)), ref)
    assert "centroid moved 0.30" in region_jump(disc(0.1, x=0.3 * size), ref)
