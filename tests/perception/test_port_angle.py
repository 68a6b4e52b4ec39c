"""The port's angle refined on the grey image (``perception.angle: grey``), on MuJoCo
renders of the keyed port under the lights where the mask's angle failed, and the
alignment's own properties on a synthetic keyed ring."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from qpservo.perception.port_angle import GreyAngle, aligned  # noqa: E402
from qpservo.perception.port_chain import PortChain, match_observation  # noqa: E402
from qpservo.perception.shape_match import ShapeModel  # noqa: E402
from qpservo.run.port_runner import with_overrides  # noqa: E402
from qpservo.task.eye_in_hand import EyeInHandTask  # noqa: E402

BASE = EyeInHandTask.from_yaml("tasks/refuel_port.yaml")
UNET = (("perception.segmenter", "unet"), ("perception.features", "matched"))
K = np.array([[192.0, 0, 159.5], [0, 192.0, 119.5], [0, 0, 1]])


def _alpha_deg(obs) -> float:
    m = obs.moments
    return float(np.degrees(0.5 * np.arctan2(2 * m.mu11, m.mu20 - m.mu02)))


def _rz(deg: float, dx_m: float = 0.0) -> np.ndarray:
    a = np.radians(deg)
    T = np.eye(4)
    T[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    T[0, 3] = dx_m
    return T


def _read_errors(lighting: str, seed: int, angle: str, yaws=(0.0, 0.4, -1.0)) -> np.ndarray:
    """The chain's alpha change against the taught view (taught in the nominal light)
    plus the camera's yaw dy [deg] about the port's axis (0 = right), at the desired pose
    moved 0.2 mm sideways; each frame a cold match (the tracker's help left out)."""
    port_world = pytest.importorskip("sim.port_world")
    mujoco = pytest.importorskip("mujoco")
    task = with_overrides(BASE, (("scene.lighting", lighting), *UNET, ("perception.angle", angle)))
    with port_world.PortWorld(task, seed=seed, image_size=(320, 240)) as w:
        chain = PortChain.from_task(task)
        taught = chain.teach(*w.desired_view(), w.intrinsics)
        out = []
        for dy in yaws:
            w.data.qpos[w._qadr] = w.ik_camera(w.T_wc_star @ _rz(dy, 0.0002))
            mujoco.mj_forward(w.model, w.data)
            chain._last = None
            f = chain.observe(*w.capture_rgbd(), w.intrinsics)
            out.append(_alpha_deg(f.observation) - _alpha_deg(taught.observation) + dy)
            if angle == "grey":
                assert f.angle is not None and f.angle.ok, f.angle
    return np.array(out)


@pytest.mark.parametrize("lighting", ["bright", "glare"])
def test_the_grey_angle_reads_a_sub_degree_yaw_under_saturating_light(lighting):
    """Bright seed 3 and glare seed 3 (episodes that ended 1.3-1.7 deg off with the
    probability's angle): the grey image's angle is within 0.3 deg of the true yaw at
    0, 0.4 and -1 deg, where the probability's template is off by more than 0.5 deg."""
    grey = _read_errors(lighting, 3, "grey")
    match = _read_errors(lighting, 3, "match")
    assert np.abs(grey).max() < 0.3, grey
    assert np.abs(match).max() > 0.5, match  # what the grey image fixes


def _keyed_ring(angle_deg: float = 0.0, shift=(0.0, 0.0), size=(240, 320)) -> np.ndarray:
    """(H, W, 3) a grey ring with a hinge block turned by ``angle_deg`` about the ring's
    centre, on red paint; each edge a one-pixel linear ramp of its exact distance (the
    rendering turns and moves with the shape; a supersampled one quantises the hinge's
    straight sides)."""
    H, W = size
    v, u = np.mgrid[:H, :W].astype(float)
    x, y = u - 160.3 - shift[0], v - 120.2 - shift[1]
    a = np.radians(angle_deg)
    xr, yr = np.cos(a) * x + np.sin(a) * y, -np.sin(a) * x + np.cos(a) * y

    def inside(d):  # coverage of a half plane at signed distance d [px] (d > 0: inside)
        return np.clip(d + 0.5, 0.0, 1.0)

    r = np.hypot(x, y)
    ring = inside(26.0 - r) * inside(r - 17.0)
    hinge = inside(xr - 28.0) * inside(38.0 - xr) * inside(6.5 - np.abs(yr))
    on = (ring + hinge)[..., None]
    img = on * np.array([200.0, 202.0, 206.0]) + (1 - on) * np.array([140.0, 20.0, 25.0])
    return np.round(img).astype(np.uint8)


def _match(img: np.ndarray, model: ShapeModel):
    mask = img[..., 1] > 110
    return model.find(np.round(255.0 * mask).astype(np.uint8))[0], mask


@pytest.mark.parametrize("turn", [0.3, -0.7, 2.0])
def test_the_alignment_reads_a_synthetic_turn(turn):
    """A keyed ring turned by ``turn`` deg and shifted by a fraction of a pixel: the read
    is the turn within 0.05 deg, resolved; the region O it gives has the taught region's
    orientation plus the turn (exactly) and the match's centroid and area."""
    taught_img = _keyed_ring()
    model = ShapeModel.from_mask(taught_img[..., 1] > 110)
    m0, _ = _match(taught_img, model)
    _, region0 = match_observation(m0, None, K, taught_img.shape[:2])
    ga = GreyAngle(taught_img, m0, region0)
    img = _keyed_ring(turn, shift=(0.37, -0.21))
    m1, _ = _match(img, model)
    read = ga.read(img, m1)
    assert read.ok, read
    assert read.theta_deg == pytest.approx(turn, abs=0.05)
    a = aligned(m0, m1, read.theta_deg)
    o0 = match_observation(m0, None, K, img.shape[:2])[0]
    o1 = match_observation(a, None, K, img.shape[:2])[0]
    assert _alpha_deg(o1) - _alpha_deg(o0) == pytest.approx(read.theta_deg, abs=1e-6)
    assert a.region.area == pytest.approx(m1.region.area, rel=1e-9)
    np.testing.assert_allclose(a.region.centroid, m1.region.centroid, atol=1e-9)


def test_a_hidden_key_is_not_resolved():
    """The key painted over: the ring's edges match, the key's pixels do not, and the
    round ring alone does not fix a rotation: the read says the angle is not resolved."""
    taught_img = _keyed_ring()
    model = ShapeModel.from_mask(taught_img[..., 1] > 110)
    m0, _ = _match(taught_img, model)
    _, region0 = match_observation(m0, None, K, taught_img.shape[:2])
    ga = GreyAngle(taught_img, m0, region0)
    img = taught_img.copy()
    img[110:131, 186:202] = (140, 20, 25)  # paint over the hinge
    read = ga.read(img, m0)
    assert not read.ok, read
    assert read.sigma_deg > 0.25 and read.key_weight < 0.5, read


def test_a_track_locked_off_is_pulled_to_the_grey_angle():
    """The match's track held 20 deg off the truth (what bright seed 8 did): the grey read
    from there is still right; region O takes it and the next frame's track starts at it
    (before: the read was rejected as too far from the match, and the servo turned the
    wrong way)."""
    from dataclasses import replace

    from qpservo.perception.port_segmentation import ClassicalPortSegmenter
    from qpservo.perception.port_soft import turned

    chain = PortChain(ClassicalPortSegmenter(), features="matched", angle="grey")
    taught = chain.teach(_keyed_ring(), None, K)
    a0 = chain._grey.a0_deg
    img = _keyed_ring(8.0)
    chain.observe(img, None, K)  # a track, right
    chain._last = turned(chain._last, -20.0)  # now held 20 deg off
    chain._last = replace(chain._last, score=0.99)
    f = chain.observe(img, None, K)
    assert f.angle is not None and f.angle.ok, f.angle
    assert f.angle.theta_deg == pytest.approx(8.0, abs=0.1)
    assert _alpha_deg(f.observation) - _alpha_deg(taught.observation) == pytest.approx(8.0, abs=0.1)
    assert chain._last.axis_angle_deg == pytest.approx(a0 + 8.0, abs=0.1)
