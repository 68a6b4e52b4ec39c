"""Soft targets, their loss, the crop windows, resumable checkpoints and the start from an
ONNX model (the ``train`` extra; skipped without PyTorch)."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnx")

from qpservo.learn import objective as obj  # noqa: E402


def test_soft_target_is_the_area_fraction_of_each_class():
    lab = np.zeros((4, 4), np.uint8)
    lab[0, 0] = 1  # one quarter of the top-left 2x2 block
    lab[2:, 2:] = 2  # the whole bottom-right block
    t = obj.soft_target(lab, (2, 2), 3).astype(float) / obj.TARGET_SCALE
    assert t.shape == (3, 2, 2)
    np.testing.assert_allclose(t[:, 0, 0], [0.75, 0.25, 0.0], atol=1 / 255)
    np.testing.assert_allclose(t[:, 1, 1], [0.0, 0.0, 1.0], atol=1 / 255)
    np.testing.assert_allclose(t.sum(axis=0), 1.0, atol=2 / 255)


def test_soft_cross_entropy_equals_cross_entropy_on_one_hot_targets():
    gen = torch.Generator().manual_seed(0)
    logits = torch.randn(2, 3, 5, 6, generator=gen)
    y = torch.randint(0, 3, (2, 5, 6), generator=gen)
    onehot = torch.nn.functional.one_hot(y, 3).permute(0, 3, 1, 2).float()
    ref = torch.nn.functional.cross_entropy(logits, y)
    assert torch.isclose(obj.soft_cross_entropy(logits, onehot), ref, atol=1e-6)
    # boundary weighting touches only mixed pixels: none here
    assert torch.isclose(obj.soft_cross_entropy(logits, onehot, boundary_weight=5.0), ref)
    mixed = onehot.clone()
    mixed[0, :, 0, 0] = torch.tensor([0.5, 0.5, 0.0])
    lo = obj.soft_cross_entropy(logits, mixed)
    hi = obj.soft_cross_entropy(logits, mixed, boundary_weight=5.0)
    per = -(mixed[0, :, 0, 0] * torch.log_softmax(logits[0, :, 0, 0], 0)).sum()
    assert torch.isclose(hi - lo, 4.0 * per / (2 * 5 * 6), atol=1e-6)


def test_crop_windows_hold_the_foreground_and_stay_inside():
    gen = np.random.default_rng(0)
    t = np.zeros((3, 2, 40, 60), np.uint8)
    t[:, 0] = 255
    t[0, :, 5:15, 40:50] = [[[0]], [[255]]]
    t[1, :, 30:38, 2:9] = [[[0]], [[255]]]
    boxes = obj.foreground_boxes(t)
    np.testing.assert_array_equal(boxes[0], [40, 5, 50, 15])
    np.testing.assert_array_equal(boxes[2], [0, 0, 60, 40])  # no foreground: all
    for _ in range(20):
        tl = obj.crop_windows(boxes[:2], (24, 16), (60, 40), gen, p_random=0.0)
        assert (tl >= 0).all() and (tl + [24, 16] <= [60, 40]).all()
        # jitter of a quarter crop around the box centre: the box's centre is inside
        centre = 0.5 * (boxes[:2, :2] + boxes[:2, 2:])
        assert ((centre >= tl) & (centre <= tl + [24, 16])).all()


def test_photometric_zero_is_identity_and_stays_in_range():
    x = torch.rand(4, 3, 8, 8)
    assert obj.photometric(x, np.random.default_rng(0), strength=0.0) is x
    y = obj.photometric(x, np.random.default_rng(0), strength=0.5)
    assert y.shape == x.shape and float(y.min()) >= 0 and float(y.max()) <= 1
    assert not torch.allclose(x, y)


def test_resumed_run_continues_exactly(tiny_data, tmp_path, monkeypatch):
    from qpservo.learn import checkpoint as ckpt
    from qpservo.learn.train import train

    kw = dict(size=(64, 48), steps=4, batch=2, lr=1e-2, threads=1, targets="soft")
    straight = train(tiny_data, tmp_path / "a.onnx", photometric_strength=0.3, **kw)
    ck = tmp_path / "c.pt"
    save = ckpt.save

    def save_then_stop(*a, **k):  # the run is stopped (Ctrl-C) right after step 2's save
        save(*a, **k)
        raise KeyboardInterrupt

    monkeypatch.setattr(ckpt, "save", save_then_stop)
    with pytest.raises(KeyboardInterrupt):
        train(tiny_data, tmp_path / "b.onnx", photometric_strength=0.3, checkpoint=ck,
              checkpoint_every=2, **kw)  # fmt: skip
    monkeypatch.setattr(ckpt, "save", save)
    assert ckpt.load(ck)["step"] == 2
    resumed = train(tiny_data, tmp_path / "b.onnx", photometric_strength=0.3, checkpoint=ck,
                    checkpoint_every=2, **kw)  # fmt: skip
    np.testing.assert_allclose(resumed.losses, straight.losses, rtol=1e-5)
    with pytest.raises(ckpt.CheckpointError, match="other settings"):
        train(tiny_data, tmp_path / "b.onnx", checkpoint=ck, **(kw | {"lr": 1e-3}))


def test_init_from_onnx_reproduces_the_exported_model(tiny_data, tmp_path):
    from qpservo.learn.net import UNet
    from qpservo.learn.onnx_init import OnnxInitError, load_onnx_weights
    from qpservo.learn.train import reference_images, train

    res = train(tiny_data, tmp_path / "m.onnx", size=(64, 48), steps=2, batch=2, threads=1)
    ref = np.load(tmp_path / "m_ref.npz")
    model = load_onnx_weights(UNet(3), res.out).eval()
    x = reference_images((64, 48)).transpose(0, 3, 1, 2).astype(np.float32) / 255.0
    with torch.no_grad():
        out = model(torch.from_numpy(x)).numpy()[:, :, ::4, ::4]
    np.testing.assert_allclose(out, ref["logits"], atol=1e-4)
    with pytest.raises(OnnxInitError, match="weight"):
        load_onnx_weights(UNet(3, base=4), res.out)
