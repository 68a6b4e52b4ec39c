"""``qpservo train-seg``: train the small U-Net on a rendered dataset and export it.

Imports PyTorch (the ``train`` extra). Writes ``MODEL.onnx`` (TorchScript exporter, fixed
input size, opset 17), ``MODEL.json`` (classes, input size, SHA-256: the runtime's sidecar)
and ``MODEL_ref.npz`` (fixed inputs and the PyTorch logits on them: the contract test
checks ``cv2.dnn`` against these without PyTorch).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from qpservo.learn.data import read_classes, read_split, to_input, to_target
from qpservo.learn.net import UNet, n_parameters
from qpservo.perception.unet import sha256_of


@dataclass(frozen=True)
class TrainResult:
    out: Path
    steps: int
    losses: tuple[float, ...]  # per step, mean batch cross-entropy
    seconds: float
    n_parameters: int
    n_samples: int
    classes: tuple[str, ...]
    extra: dict = field(default_factory=dict)


def load_arrays(root, split: str, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """All of a split at the network size: x (N, 3, h, w) float32, y (N, h, w) int64."""
    xs, ys = [], []
    for s in read_split(root, split):
        img, lab = s.load()
        xs.append(to_input(img, size))
        ys.append(to_target(lab, size))
    if not xs:
        raise ValueError(f"{root}/{split} has no samples")
    return np.stack(xs), np.stack(ys)


def class_weights(y: np.ndarray, n_classes: int) -> np.ndarray:
    """Inverse square root of each class's pixel frequency, normalised to mean 1."""
    freq = np.bincount(y.ravel(), minlength=n_classes).astype(float) + 1.0
    w = 1.0 / np.sqrt(freq / freq.sum())
    return (w / w.mean()).astype(np.float32)


def train(
    data: str | Path,
    out: str | Path,
    *,
    size: tuple[int, int] = (128, 128),
    steps: int = 300,
    batch: int = 16,
    lr: float = 3e-3,
    base: int = 8,
    seed: int = 0,
    threads: int = 2,
    weighting: str = "sqrt",
    log=None,
) -> TrainResult:
    """Train for ``steps`` Adam steps on random batches of ``data``'s train split, export.
    size: (w, h), multiples of 8. weighting: ``sqrt`` weighs each class's cross-entropy by
    the inverse square root of its pixel frequency (pushes the boundary outwards: masks
    come out dilated); ``none``: plain cross-entropy."""
    if weighting not in ("sqrt", "none"):
        raise ValueError(f"train: weighting must be 'sqrt' or 'none', got {weighting!r}")
    if size[0] % 8 or size[1] % 8:
        raise ValueError(f"train: size {size} must be multiples of 8 (three 2x poolings)")
    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    rng = np.random.default_rng(seed)
    classes = read_classes(data)
    x, y = load_arrays(data, "train", size)
    model = UNet(len(classes), base=base)
    weight = torch.from_numpy(class_weights(y, len(classes))) if weighting == "sqrt" else None
    loss_fn = nn.CrossEntropyLoss(weight=weight)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=max(steps, 2))
    losses, t0 = [], time.perf_counter()
    model.train()
    for step in range(steps):
        idx = rng.choice(len(x), size=min(batch, len(x)), replace=False)
        xb, yb = torch.from_numpy(x[idx]), torch.from_numpy(y[idx])
        if rng.random() < 0.5:  # mirror augmentation
            xb, yb = xb.flip(-1), yb.flip(-1)
        opt.zero_grad()
        loss = loss_fn(model(xb), yb)
        loss.backward()
        opt.step()
        sched.step()
        losses.append(loss.item())
        if log is not None and (step % 10 == 0 or step == steps - 1):
            log(f"step {step + 1}/{steps} loss {losses[-1]:.4f} ({time.perf_counter() - t0:.0f} s)")
    seconds = time.perf_counter() - t0
    export(model, out, classes=classes, size=size, seed=seed)
    return TrainResult(
        Path(out), steps, tuple(losses), seconds, n_parameters(model), len(x), classes
    )


REF_STRIDE = 4  # the stored reference logits are every 4th pixel (a small file)


def reference_images(size: tuple[int, int], *, seed: int = 0) -> np.ndarray:
    """Fixed contract inputs (2, h, w, 3) uint8 RGB at the network size: seeded noise, and a
    smooth colour gradient with a disc."""
    w, h = size
    rng = np.random.default_rng(seed)
    noise = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float32)
    disc = ((uu - w / 2) ** 2 + (vv - h / 2) ** 2 < (min(w, h) / 4) ** 2).astype(np.float32)
    grad = np.stack([uu / w, vv / h, 0.5 * disc + 0.2], axis=-1)
    return np.stack([noise, np.round(255 * grad).astype(np.uint8)])


def export(model: nn.Module, out: str | Path, *, classes, size, seed: int) -> Path:
    """ONNX (fixed size, opset 17), the JSON sidecar and the PyTorch reference outputs."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    model.eval()
    w, h = size
    dummy = torch.zeros(1, 3, h, w)
    torch.onnx.export(
        model,
        (dummy,),
        str(out),
        dynamo=False,
        opset_version=17,
        input_names=["image"],
        output_names=["logits"],
    )
    images = reference_images(size, seed=seed)
    x = torch.from_numpy(images.transpose(0, 3, 1, 2).astype(np.float32) / 255.0)
    with torch.no_grad():
        logits = model(x).numpy()[:, :, ::REF_STRIDE, ::REF_STRIDE]
    np.savez_compressed(
        out.with_name(out.stem + "_ref.npz"), images=images, logits=logits, stride=REF_STRIDE
    )
    sidecar = {"classes": list(classes), "input_size": [w, h], "sha256": sha256_of(out)}
    out.with_suffix(".json").write_text(json.dumps(sidecar, indent=1) + "\n")
    return out
