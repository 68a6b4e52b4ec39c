"""The dataset renderer: labels are the segmentation render's, regimes change what they
claim, the index records seeds and regimes, the run is resumable, held-out seeds are
disjoint from the training seeds."""

import json

import cv2
import numpy as np
import pytest

from qpservo.learn.data import read_classes, read_split
from qpservo.task.spec import Task
from sim.dataset import REGIMES, TEST_SEED_BASE, StereoRenderer, draw_params, render_split

SIZE = (96, 72)


@pytest.fixture(scope="module")
def task():
    return Task.from_yaml("tasks/cylinder.yaml")


@pytest.fixture(scope="module")
def renderer(task):
    r = StereoRenderer(task, size=SIZE)
    yield r
    r.world.close()


def test_labels_are_the_segmentation_render(renderer):
    img, lab, rec = renderer.render(7, "nominal")
    assert img.shape == (SIZE[1], SIZE[0], 3) and img.dtype == np.uint8
    seg = renderer.world.segmentation(rec["view"])
    assert np.array_equal(lab == 1, seg["peg"])
    assert np.array_equal(lab == 2, seg["hole"] & ~seg["peg"])
    assert (lab == 1).sum() > 50 and (lab == 2).sum() > 50


def test_regimes_do_what_they_say(renderer):
    mean = {
        r: renderer.render(11, r)[0].astype(float).mean() for r in ("dark", "nominal", "bright")
    }
    assert mean["dark"] < mean["nominal"] < mean["bright"]
    sharp = renderer.render(11, "nominal")[0]
    blurred = renderer.render(11, "defocus")[0]
    lap = [
        cv2.Laplacian(cv2.cvtColor(i, cv2.COLOR_RGB2GRAY), cv2.CV_64F).var()
        for i in (sharp, blurred)
    ]
    assert lap[1] < lap[0]


def test_same_seed_same_sample(renderer):
    a = renderer.render(3, "glare")
    b = renderer.render(3, "glare")
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2] == b[2]


def test_unknown_regime_is_an_error():
    with pytest.raises(ValueError, match="unknown lighting regime"):
        draw_params("moonlight", np.random.default_rng(0), 2)


def test_render_split_index_resume_and_heldout(task, tmp_path):
    logs = []
    assert render_split([task], tmp_path, "train", 3, size=SIZE, log=logs.append) == 3
    assert any("3/3" in m for m in logs)
    assert render_split([task], tmp_path, "train", 3, size=SIZE) == 0  # resumed: nothing new
    assert render_split([task], tmp_path, "train", 4, size=SIZE) == 1
    assert render_split([task], tmp_path, "test", 2, size=SIZE) == 2
    assert read_classes(tmp_path) == ("background", "peg", "hole")
    train, test = read_split(tmp_path, "train"), read_split(tmp_path, "test")
    assert [s.seed for s in train] == [0, 1, 2, 3]
    assert all(s.seed >= TEST_SEED_BASE for s in test)
    for s in train + test:
        assert s.regime == REGIMES[s.seed % len(REGIMES)]
        img, lab = s.load()
        assert img.shape[:2] == lab.shape and set(np.unique(lab)) <= {0, 1, 2}
        assert "light_scale" in s.record["params"]
    lines = (tmp_path / "train" / "index.jsonl").read_text().splitlines()
    assert len({json.loads(x)["id"] for x in lines}) == 4


def test_port_family_labels_are_the_region_mask(tmp_path):
    from qpservo.task.eye_in_hand import EyeInHandTask
    from sim.dataset import PortRenderer

    r = PortRenderer(EyeInHandTask.from_yaml("tasks/refuel_port.yaml"), size=SIZE)
    img, lab, rec = r.render(4, "coloured")
    q = r.world.q0 + rec["params"]["pose_blend"] * (r.world.desired_q - r.world.q0)
    assert np.array_equal(lab == 1, r.world.region_mask(q)) and (lab == 1).sum() > 20
    assert img.shape == (SIZE[1], SIZE[0], 3) and rec["view"] == "wrist"
    r.world.close()


def test_one_family_per_dataset(task, tmp_path):
    from qpservo.task.eye_in_hand import EyeInHandTask

    port = EyeInHandTask.from_yaml("tasks/refuel_port.yaml")
    with pytest.raises(ValueError, match="one task family per dataset"):
        render_split([task, port], tmp_path, "train", 1, size=SIZE)
