"""Lighting presets (``scene.lighting``) on real renders of both worlds: each changes the
frames as it claims, nominal changes nothing, teaching sees the nominal light."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from qpservo.settings.lighting import LIGHTING_PRESETS, LightingSettings
from qpservo.task.eye_in_hand import EyeInHandTask
from qpservo.task.spec import Task, TaskError
from sim.lighting import PRESETS, preset_params
from sim.port_world import PortWorld
from sim.world import World

SIZE = (160, 120)
BASE = EyeInHandTask.from_yaml("tasks/refuel_port.yaml")


def port_task(lighting) -> EyeInHandTask:
    d = BASE.model_dump()
    d["scene"]["lighting"] = lighting
    return EyeInHandTask.from_dict(d)


def frame(preset: str, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    with PortWorld(port_task(preset), seed=seed, image_size=SIZE) as w:
        rgb, _ = w.capture_rgbd()
        return rgb, w.region_mask()


def sharpness(img: np.ndarray) -> float:
    return float(cv2.Laplacian(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), cv2.CV_64F).var())


@pytest.fixture(scope="module")
def nominal():
    return frame("nominal")


def test_presets_are_one_list():
    assert PRESETS == LIGHTING_PRESETS and len(PRESETS) == 10
    assert LightingSettings.model_validate("dark").preset == "dark"
    s = LightingSettings.model_validate({"preset": "flicker", "seed": 4})
    assert (s.preset, s.seed) == ("flicker", 4)
    with pytest.raises(TaskError, match="lighting"):
        port_task("disco")
    with pytest.raises(ValueError, match="unknown lighting preset"):
        preset_params("disco", 0, 2)


def test_nominal_is_the_scene_as_built(nominal):
    d = BASE.model_dump()
    del d["scene"]["lighting"]
    with PortWorld(EyeInHandTask.from_dict(d), seed=1, image_size=SIZE) as w:
        rgb, _ = w.capture_rgbd()
    assert np.array_equal(rgb, nominal[0])


def test_brightness_presets(nominal):
    ring = nominal[1]
    mean = {p: frame(p)[0][ring].astype(float).mean() for p in ("dark", "bright")}
    assert mean["dark"] < 0.5 * nominal[0][ring].mean() < mean["bright"]
    bright = frame("bright")[0]
    assert (bright[ring].max(-1) >= 250).mean() > 0.5  # saturating highlights on the steel
    assert (nominal[0][ring].max(-1) >= 250).mean() < 0.3


def test_coloured_changes_the_colour_balance(nominal):
    rgb = frame("coloured")[0].reshape(-1, 3).astype(float).mean(0)
    ref = nominal[0].reshape(-1, 3).astype(float).mean(0)
    assert np.ptp(rgb / ref) > 0.05


def test_blur_lowers_sharpness_noise_adds_noise(nominal):
    s0 = sharpness(nominal[0])
    assert sharpness(frame("defocus")[0]) < 0.3 * s0
    assert sharpness(frame("motion_blur")[0]) < 0.6 * s0
    noisy = frame("noise")[0].astype(float)
    assert 3.0 < np.std(noisy - nominal[0]) < 30.0


def test_same_seed_same_frame_other_seed_other_draw():
    a, b = frame("noise", 3)[0], frame("noise", 3)[0]
    assert np.array_equal(a, b)
    assert preset_params("glare", 1, 2) != preset_params("glare", 2, 2)


def test_flicker_varies_over_time_and_teaching_is_nominal(nominal):
    with PortWorld(port_task("flicker"), seed=1, image_size=SIZE) as w:
        taught, _ = w.desired_view()
        means = []
        for _ in range(40):
            w.tick()
            means.append(w.capture_rgbd()[0].mean())
    with PortWorld(port_task("nominal"), seed=1, image_size=SIZE) as w:
        assert np.array_equal(taught, w.desired_view()[0])
    assert max(means) > 1.4 * min(means)


def test_occluder_covers_part_of_the_ring_then_moves_on(nominal):
    with PortWorld(port_task("occluder"), seed=1, image_size=SIZE) as w:
        ring = w.region_mask()
        first, _ = w.capture_rgbd()
        covered = []
        for _ in range(100):
            w.tick()
            rgb, _ = w.capture_rgbd()
            diff = np.abs(rgb.astype(int) - nominal[0]).max(-1)
            covered.append(float((diff[ring] > 60).mean()))
        assert (w.region_mask() ^ ring).mean() < 0.005  # scoring renders never see it
    assert np.array_equal(first, nominal[0])  # not in view at the start
    k = int(np.argmax(covered))
    assert 0.1 < covered[k] < 0.8  # part of the ring
    assert covered[-1] == 0.0 and 0 < k < len(covered) - 1  # and it has moved on


def test_stereo_world_dark_flicker_occluder():
    base = Task.from_yaml("tasks/cylinder.yaml")

    def world(preset: str) -> World:
        d = base.model_dump()
        d["scene"]["lighting"] = preset
        return World(Task.from_dict(d), seed=2, image_size=SIZE)

    with world("nominal") as w:
        ref = w.render("left")
        hole = w.segmentation("left")["hole"]
    with world("dark") as w:
        assert w.render("left").mean() < 0.7 * ref.mean()
    with world("occluder") as w:
        assert np.array_equal(w.render("left"), ref)
        covered = []
        for _ in range(90):
            w.tick()
            img = w.render("left")
            covered.append(float((np.abs(img.astype(int) - ref).max(-1)[hole] > 60).mean()))
    assert max(covered) > 0.03 and covered[-1] < 0.005  # part of the fixture, then gone
