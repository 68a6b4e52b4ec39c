"""UNetSegmenter (cv2.dnn, no PyTorch): the shipped model's contract against its stored
PyTorch outputs, the Segmenter interface on a real render, the task-file switch, and clear
errors for a missing or corrupt model."""

import json
import shutil

import numpy as np
import pytest

from qpservo.perception import UNetSegmenter, segment
from qpservo.perception.port_segmentation import Segmenter
from qpservo.perception.segmentation import iou
from qpservo.perception.unet import MODELS_DIR, ModelFileError, sha256_of
from qpservo.settings import PerceptionSettings
from qpservo.task.eye_in_hand import EyeInHandTask
from qpservo.task.spec import Task

SHIPPED = MODELS_DIR / "unet_stereo.onnx"
PORT = MODELS_DIR / "unet_port.onnx"


@pytest.fixture(scope="module")
def seg():
    return UNetSegmenter(SHIPPED)


@pytest.fixture(scope="module")
def render():
    """A held-out-seed render of the peg-in-hole cell (nominal light) and its labels."""
    from sim.dataset import TEST_SEED_BASE, StereoRenderer

    r = StereoRenderer(Task.from_yaml("tasks/cylinder.yaml"), size=(320, 240))
    img, lab, _ = r.render(TEST_SEED_BASE + 900, "nominal")
    r.world.close()
    return img, lab


@pytest.mark.parametrize("path", [SHIPPED, PORT], ids=lambda p: p.stem)
def test_shipped_model_through_cv2_dnn_matches_stored_pytorch_outputs(path):
    seg = UNetSegmenter(path)
    ref = np.load(path.with_name(path.stem + "_ref.npz"))
    k = int(ref["stride"])
    assert ref["images"].shape[1:3] == seg.info.input_size[::-1]
    for img, logits in zip(ref["images"], ref["logits"], strict=True):
        out = seg.logits(img)[0][:, ::k, ::k]
        np.testing.assert_allclose(out, logits, atol=1e-4, rtol=0)


@pytest.mark.parametrize("path", [SHIPPED, PORT], ids=lambda p: p.stem)
def test_shipped_models_fit_the_size_budget(path):
    assert path.stat().st_size <= 2_000_000


def test_segmenter_interface_on_a_render(seg, render):
    img, lab = render
    assert isinstance(seg, Segmenter)
    masks = seg.segment(img)
    assert set(masks) == {"peg", "hole"}
    for m in masks.values():
        assert m.dtype == bool and m.shape == img.shape[:2]
    assert not (masks["peg"] & masks["hole"]).any()
    assert iou(masks["peg"], lab == 1) > 0.7
    assert iou(masks["hole"], lab == 2) > 0.7


def test_for_task_picks_the_family_model():
    s = UNetSegmenter.for_task(Task.from_yaml("tasks/cylinder.yaml"))
    assert s.path == SHIPPED and s.names == ("peg", "hole")


@pytest.mark.parametrize("name", ["refuel_port", "refuel_port_keyless"])
def test_for_task_picks_the_port_model_for_the_port_tasks(name):
    s = UNetSegmenter.for_task(EyeInHandTask.from_yaml(f"tasks/{name}.yaml"))
    assert s.path == PORT and s.names == ("port_top",)


def test_port_model_on_a_held_out_render():
    """A held-out-seed wrist-camera render under dim light, where the classical threshold
    finds no port: the U-Net's port_top against the render's label."""
    from sim.dataset import TEST_SEED_BASE, PortRenderer

    r = PortRenderer(EyeInHandTask.from_yaml("tasks/refuel_port.yaml"), size=(320, 240))
    img, lab, _ = r.render(TEST_SEED_BASE + 902, "dark")
    r.world.close()
    masks = UNetSegmenter(PORT).segment(img)
    assert set(masks) == {"port_top"} and masks["port_top"].shape == img.shape[:2]
    assert iou(masks["port_top"], lab == 1) > 0.85


def test_for_task_without_a_shipped_model_says_so(tmp_path, monkeypatch):
    class PortTask:
        mode = "eye_in_hand"

    monkeypatch.setattr("qpservo.perception.unet.MODELS_DIR", tmp_path)
    with pytest.raises(ModelFileError, match="no shipped U-Net for the 'port'"):
        UNetSegmenter.for_task(PortTask())


def test_missing_model_file(tmp_path):
    with pytest.raises(ModelFileError, match="not found"):
        UNetSegmenter(tmp_path / "nope.onnx")


def test_corrupt_model_file(tmp_path):
    bad = tmp_path / "m.onnx"
    shutil.copy(SHIPPED, bad)
    shutil.copy(SHIPPED.with_suffix(".json"), bad.with_suffix(".json"))
    data = bytearray(bad.read_bytes())
    data[len(data) // 2] ^= 0xFF
    bad.write_bytes(bytes(data))
    with pytest.raises(ModelFileError, match="corrupt"):
        UNetSegmenter(bad)


def test_unloadable_model_with_matching_sidecar(tmp_path):
    bad = tmp_path / "m.onnx"
    bad.write_bytes(b"not an onnx graph")
    side = json.loads(SHIPPED.with_suffix(".json").read_text())
    side["sha256"] = sha256_of(bad)
    bad.with_suffix(".json").write_text(json.dumps(side))
    with pytest.raises(ModelFileError, match="cannot load"):
        UNetSegmenter(bad)


def test_missing_or_bad_sidecar(tmp_path):
    m = tmp_path / "m.onnx"
    shutil.copy(SHIPPED, m)
    with pytest.raises(ModelFileError, match="sidecar .* is missing"):
        UNetSegmenter(m)
    m.with_suffix(".json").write_text('{"classes": ["peg"], "input_size": [8, 8], "sha256": ""}')
    with pytest.raises(ModelFileError, match="background"):
        UNetSegmenter(m)


def test_bad_image_is_a_value_error(seg):
    with pytest.raises(ValueError, match="uint8 RGB"):
        seg.segment(np.zeros((10, 10), np.uint8))


def test_perception_segmenter_setting(render):
    img, lab = render
    default = PerceptionSettings()
    assert default.segmenter == "hsv"
    hsv = segment(img, default, view="left")
    unet = segment(img, PerceptionSettings(segmenter="unet"), view="left")
    for name, k in (("peg", 1), ("hole", 2)):
        assert iou(unet[name].mask, lab == k) > 0.7
        assert unet[name].outer.shape[1] == 2 and hsv[name].area_px > 0
    assert Task.from_yaml("tasks/square.yaml").perception.segmenter == "hsv"


def test_upsampling_the_objects_box_equals_upsampling_the_frame(seg, render):
    """argmax_upsampled resizes only the box around the non-background network pixels;
    the labels are the whole frame's (a shipped model's logits, and random ones with
    objects at the frame's edges), at integer and non-integer scales."""
    from qpservo.perception.unet import _argmax_resized, argmax_upsampled

    img, _ = render
    logits = [seg.logits(img)[0]]
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = rng.normal(0, 1, (3, 120, 160)).astype(np.float32)
        x[0] += 3
        r, c = rng.integers(0, 120), rng.integers(0, 160)
        x[1, max(r - 5, 0) : r + 5, max(c - 5, 0) : c + 5] += 6
        x[2, :3] += rng.choice([0.0, 6.0])
        x[1, :, -2:] += rng.choice([0.0, 6.0])
        logits.append(x)
    logits.append(np.stack([np.ones((120, 160)), np.zeros((120, 160)), np.zeros((120, 160))]))
    for lg in logits:
        for size in ((640, 480), (320, 240), (160, 120), (400, 300)):
            np.testing.assert_array_equal(argmax_upsampled(lg, size), _argmax_resized(lg, size))


def test_refinement_window_scales_with_the_network_pixel(seg, render):
    """3 network pixels + 1 (never below the band's 2 band + 3): 7 px at 320x240, where the
    held-out set is (the same masks as before the rule), 13 px at 640x480."""
    from qpservo.perception.unet_refine import refine_masks

    assert [seg.window_px(w) for w in (320, 640, 1280)] == [7, 13, 25]
    img, _ = render  # 320x240
    lab = seg.labels(img)
    masks = {n: lab == k for k, n in enumerate(seg.info.classes) if k > 0}
    old = refine_masks(img, masks, band_px=2, window_px=7)
    new = seg.segment(img)
    for n in masks:
        np.testing.assert_array_equal(new[n], old[n])
