"""The chain's angle from the U-Net's probability, its auto gain and the periodic cold
search, on MuJoCo renders of the keyed port (and the contour turn on a real match)."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from qpservo.perception.port_chain import PortChain  # noqa: E402
from qpservo.perception.port_segmentation import ClassicalPortSegmenter  # noqa: E402
from qpservo.perception.port_soft import turned  # noqa: E402
from qpservo.perception.shape_match import ShapeModel  # noqa: E402
from qpservo.run.port_runner import with_overrides  # noqa: E402
from qpservo.task.eye_in_hand import EyeInHandTask  # noqa: E402

port_world = pytest.importorskip("sim.port_world")
mujoco = pytest.importorskip("mujoco")
BASE = EyeInHandTask.from_yaml("tasks/refuel_port.yaml")
UNET = (("perception.segmenter", "unet"), ("perception.features", "matched"))


def _alpha_deg(obs) -> float:
    m = obs.moments
    return float(np.degrees(0.5 * np.arctan2(2 * m.mu11, m.mu20 - m.mu02)))


def _rz(deg: float) -> np.ndarray:
    a = np.radians(deg)
    T = np.eye(4)
    T[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    return T


def _yaw_reads(lighting: str, soft: bool, yaws=(1.0, -1.0, 0.3)):
    """The chain's alpha change [deg] (against the taught view) at camera yaws ``yaws``
    [deg] about the port's axis from the desired pose, and the true yaw errors."""
    task = with_overrides(BASE, (("scene.lighting", lighting), *UNET, ("perception.soft", soft)))
    with port_world.PortWorld(task, seed=0, image_size=(320, 240)) as w:
        chain = PortChain.from_task(task)
        K = w.intrinsics
        taught = chain.teach(*w.desired_view(), K)
        reads = []
        for dy in yaws:
            w.data.qpos[w._qadr] = w.ik_camera(w.T_wc_star @ _rz(dy))
            mujoco.mj_forward(w.model, w.data)
            assert w.truth().error["yaw_deg"] == pytest.approx(abs(dy), abs=0.02)
            chain._last = None
            f = chain.observe(*w.capture_rgbd(), K)
            reads.append(_alpha_deg(f.observation) - _alpha_deg(taught.observation))
    return np.array(reads)


@pytest.mark.parametrize("lighting", ["nominal", "dark"])
def test_the_hinge_angle_follows_a_sub_degree_yaw(lighting):
    """A turn of the camera by dy about the port's axis turns the image by -dy: the
    chain's alpha follows within 0.3 deg (the hard mask's match reads a 1 deg turn as
    ~0: its hinge keeps its pixels)."""
    reads = _yaw_reads(lighting, soft=True)
    assert np.abs(reads - np.array([-1.0, 1.0, -0.3])).max() < 0.3, reads


def test_turned_match_turns_its_moments_angle():
    """Turning a real match's contours by 2 deg about its reference point turns the
    region's orientation alpha by 2 deg and keeps its area."""
    v, u = np.mgrid[:120, :160]
    d2 = (u - 80.3) ** 2 + (v - 60.2) ** 2
    mask = (d2 <= 30**2) & (d2 >= 18**2)
    mask |= (np.abs(v - 60) <= 4) & (u >= 105) & (u <= 115)  # the hinge
    model = ShapeModel.from_mask(mask)
    m = model.find(np.round(255.0 * mask).astype(np.uint8))[0]
    t = turned(m, 2.0)

    def alpha(r):
        mm = r.moments()
        xg, yg = mm[(1, 0)] / mm[(0, 0)], mm[(0, 1)] / mm[(0, 0)]
        mu20 = mm[(2, 0)] - xg * mm[(1, 0)]
        mu11 = mm[(1, 1)] - xg * mm[(0, 1)]
        mu02 = mm[(0, 2)] - yg * mm[(0, 1)]
        return np.degrees(0.5 * np.arctan2(2 * mu11, mu20 - mu02))

    assert alpha(t.region) - alpha(m.region) == pytest.approx(2.0, abs=1e-6)
    assert t.region.area == pytest.approx(m.region.area, rel=1e-9)
    assert t.angle_deg == pytest.approx(m.angle_deg + 2.0)


def test_auto_gain_lets_the_threshold_see_in_the_dark():
    """exposure: fixed -> the dark frame's threshold finds no port; taught -> the frame
    brightened to the taught view's 99th percentile, the port found. A frame as bright
    as the taught one is left untouched."""
    task = with_overrides(BASE, (("scene.lighting", "dark"),))
    with port_world.PortWorld(task, seed=0, image_size=(320, 240)) as w:
        K = w.intrinsics
        taught, dark = w.desired_view(), w.capture_rgbd()
        seen = {}
        for exposure in ("fixed", "taught"):
            chain = PortChain(ClassicalPortSegmenter(), exposure=exposure)
            chain.teach(*taught, K)
            seen[exposure] = chain.observe(*dark, K).status
            assert chain._expose(taught[0]) is taught[0]
    assert seen == {"fixed": "lost", "taught": "mask"}


def test_a_periodic_cold_search_leaves_a_wrong_track():
    """A track held 30 deg off (inside its +-6 deg window the wrong angle is all it can
    reach): the cold search every verify_every frames finds the right one."""
    from dataclasses import replace

    from qpservo.task.eye_in_hand import MatchSettings

    with port_world.PortWorld(BASE, seed=1, image_size=(320, 240)) as w:
        K = w.intrinsics
        chain = PortChain(
            ClassicalPortSegmenter(), features="matched", match=MatchSettings(verify_every=1)
        )
        chain.teach(*w.desired_view(), K)
        rgb, depth = w.capture_rgbd()
        right = chain.observe(rgb, depth, K)
        good = chain._last
        chain._last = replace(good, angle_deg=good.angle_deg + 30.0)
        f = chain.observe(rgb, depth, K)
    assert f.status == "reacquired"
    assert chain._last.angle_deg == pytest.approx(good.angle_deg, abs=0.5)
    assert right.observation is not None
