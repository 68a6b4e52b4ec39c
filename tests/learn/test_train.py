"""Training pipeline smoke test (needs the ``train`` extra; skipped without PyTorch): a few
steps on tiny renders lower the loss, the export loads in cv2.dnn and matches PyTorch, and
the sidecar lets UNetSegmenter run it. Without PyTorch the CLI says what to install."""

import sys

import numpy as np
import pytest

from qpservo.cli.main import main
from qpservo.perception.unet import UNetSegmenter


def test_a_few_steps_lower_the_loss_and_export_round_trips(tiny_data, tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("onnx")
    from qpservo.learn.train import train

    res = train(tiny_data, tmp_path / "m.onnx", size=(64, 48), steps=4, batch=4, lr=1e-2)
    assert len(res.losses) == 4 and res.n_samples == 4
    assert res.losses[-1] < res.losses[0]
    seg = UNetSegmenter(res.out)
    ref = np.load(tmp_path / "m_ref.npz")
    for img, logits in zip(ref["images"], ref["logits"], strict=True):
        out = seg.logits(img)[0][:, :: int(ref["stride"]), :: int(ref["stride"])]
        np.testing.assert_allclose(out, logits, atol=1e-4)
    masks = seg.segment(np.zeros((120, 160, 3), np.uint8))
    assert set(masks) == {"peg", "hole"} and masks["peg"].shape == (120, 160)


def test_train_seg_without_torch_says_install_the_extra(tiny_data, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "torch", None)  # import torch -> ModuleNotFoundError
    monkeypatch.delitem(sys.modules, "qpservo.learn.train", raising=False)
    rc = main(["train-seg", "--data", str(tiny_data), "--out", str(tmp_path / "m.onnx")])
    assert rc == 2
    assert "train extra" in capsys.readouterr().err


def test_class_weights_and_bad_weighting(tiny_data, tmp_path):
    pytest.importorskip("torch")
    from qpservo.learn.train import class_weights, train

    w = class_weights(np.array([0] * 90 + [1] * 9 + [2] * 1), 3)
    assert w[0] < w[1] < w[2] and np.isclose(w.mean(), 1.0)
    with pytest.raises(ValueError, match="weighting"):
        train(tiny_data, tmp_path / "m.onnx", size=(64, 48), steps=1, weighting="cubic")


def test_train_seg_cli_rejects_a_bad_crop_and_a_mismatched_resume(tiny_data, tmp_path, capsys):
    pytest.importorskip("torch")
    out = str(tmp_path / "m.onnx")
    base = ["train-seg", "--data", str(tiny_data), "--out", out, "--size", "64x48"]
    assert main([*base, "--crop", "12"]) == 2
    assert "WxH" in capsys.readouterr().err
    ck = str(tmp_path / "c.pt")
    assert main([*base, "--steps", "2", "--batch", "2", "--checkpoint", ck]) == 0
    assert main([*base, "--steps", "3", "--batch", "2", "--checkpoint", ck]) == 2
    assert "other settings" in capsys.readouterr().err
