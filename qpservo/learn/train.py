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

from qpservo.learn import checkpoint as ckpt
from qpservo.learn.data import read_classes, read_split, to_input, to_target
from qpservo.learn.net import UNet, n_parameters
from qpservo.learn.objective import (
    TARGET_SCALE,
    crop_windows,
    foreground_boxes,
    photometric,
    soft_cross_entropy,
    soft_target,
)
from qpservo.learn.onnx_init import freeze_batchnorm, load_onnx_weights
from qpservo.perception.unet import sha256_of


@dataclass(frozen=True)
class TrainResult:
    out: Path
    steps: int
    losses: tuple[float, ...]  # per step, mean batch loss (from step 1, resumed runs too)
    seconds: float  # this invocation's training time (a resumed run: since the resume)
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


def load_soft(root, split: str, size: tuple[int, int], n_classes: int):
    """All of a split at the network size, compact: x (N, 3, h, w) uint8 (``to_input`` x 255),
    t (N, C, h, w) uint8 soft targets (``objective.soft_target``)."""
    xs, ts = [], []
    for s in read_split(root, split):
        img, lab = s.load()
        xs.append(np.round(255.0 * to_input(img, size)).astype(np.uint8))
        ts.append(soft_target(lab, size, n_classes))
    if not xs:
        raise ValueError(f"{root}/{split} has no samples")
    return np.stack(xs), np.stack(ts)


def class_weights(y: np.ndarray, n_classes: int) -> np.ndarray:
    """Inverse square root of each class's pixel frequency, normalised to mean 1."""
    freq = np.bincount(y.ravel(), minlength=n_classes).astype(float) + 1.0
    w = 1.0 / np.sqrt(freq / freq.sum())
    return (w / w.mean()).astype(np.float32)


def _check_options(size, weighting: str, targets: str) -> None:
    if weighting not in ("sqrt", "none"):
        raise ValueError(f"train: weighting must be 'sqrt' or 'none', got {weighting!r}")
    if targets not in ("soft", "hard"):
        raise ValueError(f"train: targets must be 'soft' or 'hard', got {targets!r}")
    if size[0] % 8 or size[1] % 8:
        raise ValueError(f"train: size {size} must be multiples of 8 (three 2x poolings)")


def _class_weight(t: np.ndarray, n_classes: int):
    """Per-class loss weights (n_classes,) from the soft targets t (N, C, H, W): the inverse
    square root of each class's pixel frequency (``class_weights``)."""
    return torch.from_numpy(class_weights(t.argmax(axis=1), n_classes))


def _loss(logits, tb, *, targets: str, weight, boundary: float):
    """The batch's loss: cross-entropy on the class index (``hard``) or on the class
    fractions (``soft``, mixed pixels weighted by ``boundary``)."""
    if targets == "hard":
        return nn.functional.cross_entropy(logits, tb.argmax(dim=1), weight=weight)
    return soft_cross_entropy(logits, tb, class_weight=weight, boundary_weight=boundary)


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
    targets: str = "hard",
    boundary_weight: float = 1.0,
    photometric_strength: float = 0.0,
    checkpoint: str | Path | None = None,
    checkpoint_every: int = 50,
    init: str | Path | None = None,
    crop: tuple[int, int] | None = None,
    log=None,
) -> TrainResult:
    """Train for ``steps`` Adam steps (one-cycle schedule) on random batches of ``data``'s
    train split, export. size: (w, h), multiples of 8. weighting: ``sqrt`` weighs each
    class by the inverse square root of its pixel frequency (masks come out dilated);
    ``none``: plain. targets: ``hard`` (nearest-resized class index) or ``soft`` (class
    fractions per network pixel, ``objective``), boundary_weight: the weight of the soft
    targets' mixed pixels. photometric_strength: random gain / tint / gamma (0: off).
    checkpoint: save the training state there every ``checkpoint_every`` steps and resume
    from it when it exists (same options required). init: start from the weights of this
    checkpoint or ONNX model (a fine-tuning run with its own schedule; from an ONNX file the
    BatchNorms stay frozen, ``onnx_init``). crop: train on (cw, ch) windows around the
    objects (``objective.crop_windows``) instead of whole images: cheaper steps, the same
    fully convolutional network."""
    _check_options(size, weighting, targets)
    config = {  # what a resumed checkpoint must have been trained with
        "data": str(Path(data).resolve()), "size": list(size), "steps": steps, "batch": batch,
        "lr": lr, "base": base, "seed": seed, "weighting": weighting, "targets": targets,
        "boundary_weight": boundary_weight, "photometric": photometric_strength,
        "init": None if init is None else str(init), "crop": None if crop is None else list(crop),
    }  # fmt: skip
    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    gen = np.random.default_rng(seed)
    classes = read_classes(data)
    x, t = load_soft(data, "train", size, len(classes))
    model = UNet(len(classes), base=base)
    frozen_bn = _initial_weights(model, init)
    boxes = foreground_boxes(t) if crop is not None else None
    weight = _class_weight(t, len(classes)) if weighting == "sqrt" else None
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=max(steps, 2))
    losses: list[float] = []
    if checkpoint is not None and Path(checkpoint).is_file():
        losses = _resume(checkpoint, config, model=model, opt=opt, sched=sched, gen=gen)
        if log is not None:
            log(f"resumed from {checkpoint} at step {len(losses)}/{steps}")
    t0 = time.perf_counter()
    model.train()
    if frozen_bn:
        freeze_batchnorm(model)
    for step in range(len(losses), steps):
        xb, tb = _batch(x, t, boxes, gen, batch=batch, crop=crop, photo=photometric_strength)
        opt.zero_grad()
        loss = _loss(model(xb), tb, targets=targets, weight=weight, boundary=boundary_weight)
        loss.backward()
        opt.step()
        sched.step()
        losses.append(loss.item())
        done = step + 1
        if checkpoint is not None and (done % checkpoint_every == 0 or done == steps):
            ckpt.save(checkpoint, model=model, opt=opt, sched=sched, gen=gen, step=done,
                      losses=losses, config=config)  # fmt: skip
        if log is not None and (step % 10 == 0 or done == steps):
            log(f"step {done}/{steps} loss {losses[-1]:.4f} ({time.perf_counter() - t0:.0f} s)")
    export(model, out, classes=classes, size=size, seed=seed)
    return TrainResult(Path(out), steps, tuple(losses), time.perf_counter() - t0,
                       n_parameters(model), len(x), classes)  # fmt: skip


def _initial_weights(model: UNet, init: str | Path | None) -> bool:
    """Load ``init`` (a .pt checkpoint or an .onnx) into ``model``; True for an ONNX start
    (its BatchNorms must stay frozen, ``onnx_init``)."""
    if init is None:
        return False
    if str(init).endswith(".onnx"):
        load_onnx_weights(model, init)
        return True
    model.load_state_dict(ckpt.load(init)["model"])
    return False


def _resume(path, config: dict, *, model, opt, sched, gen) -> list[float]:
    """Restore a saved run's state in place; its losses so far."""
    state = ckpt.load(path)
    ckpt.check_same_run(state, config, path)
    model.load_state_dict(state["model"])
    opt.load_state_dict(state["opt"])
    sched.load_state_dict(state["sched"])
    gen.bit_generator.state = state["gen"]
    return list(state["losses"])


def _batch(x, t, boxes, gen: np.random.Generator, *, batch: int, crop, photo: float):
    """One augmented batch: images (B, 3, h, w) float in [0, 1], soft targets (B, C, h, w)
    (crops around the objects when ``crop``; mirrored with probability 1/2; photometric)."""
    idx = gen.choice(len(x), size=min(batch, len(x)), replace=False)
    xs, ts = x[idx], t[idx]
    if crop is not None and boxes is not None:
        tl = crop_windows(boxes[idx], crop, (x.shape[3], x.shape[2]), gen)
        xs, ts = _cut(xs, tl, crop), _cut(ts, tl, crop)
    xb = torch.from_numpy(xs.astype(np.float32) / 255.0)
    tb = torch.from_numpy(ts.astype(np.float32) / TARGET_SCALE)
    if gen.random() < 0.5:  # mirror augmentation
        xb, tb = xb.flip(-1), tb.flip(-1)
    return photometric(xb, gen, strength=photo), tb


def _cut(a: np.ndarray, top_left: np.ndarray, crop: tuple[int, int]) -> np.ndarray:
    """(N, C, h, w) -> (N, C, ch, cw) windows at top_left (N, 2) (u, v)."""
    cw, ch = crop
    return np.stack([s[:, v : v + ch, u : u + cw] for s, (u, v) in zip(a, top_left, strict=True)])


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
    model.train(False)  # inference mode (nn.Module.eval)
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


def export_checkpoint(
    checkpoint: str | Path, out: str | Path, *, size: tuple[int, int] | None = None
) -> Path:
    """Export a checkpoint's model (at its training size, or at ``size`` (w, h): the network
    is fully convolutional, e.g. 256x256 for the issue's timing figure)."""
    state = ckpt.load(checkpoint)
    cfg = state["config"]
    classes = read_classes(cfg["data"])
    model = UNet(len(classes), base=int(cfg["base"]))
    model.load_state_dict(state["model"])
    use = tuple(size) if size is not None else tuple(cfg["size"])
    return export(model, out, classes=classes, size=use, seed=int(cfg["seed"]))
