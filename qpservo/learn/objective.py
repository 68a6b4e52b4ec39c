"""What the U-Net is trained on: soft targets, their loss, and the batch augmentation
(PyTorch; the ``train`` extra).

Soft targets: each class's pixel fraction in the network pixel (the one-hot label
area-averaged down to the network size), so a boundary pixel half covered by the peg
asks for p(peg) = 0.5. The bilinearly upsampled logits' arg-max then places the edge
between network pixels, where a nearest-neighbour target can only place it on their
borders. The loss is the cross-entropy against these fractions, with the pixels that
have a mixed target (the boundary) weighted ``boundary_weight`` times.
"""

from __future__ import annotations

import numpy as np
import torch

TARGET_SCALE = 255.0  # soft targets are stored as uint8 fractions


def soft_target(label: np.ndarray, size: tuple[int, int], n_classes: int) -> np.ndarray:
    """(H, W) class index -> (C, h, w) uint8 class fractions x 255 at size (w, h)
    (``cv2.INTER_AREA`` of the one-hot label)."""
    import cv2

    onehot = np.stack([(label == k).astype(np.float32) for k in range(n_classes)], axis=-1)
    frac = cv2.resize(onehot, size, interpolation=cv2.INTER_AREA).reshape(
        size[1], size[0], n_classes
    )
    frac = frac / np.maximum(frac.sum(axis=-1, keepdims=True), 1e-6)
    return np.round(TARGET_SCALE * frac.transpose(2, 0, 1)).astype(np.uint8)


def soft_cross_entropy(
    logits: torch.Tensor,
    target: torch.Tensor,
    *,
    class_weight: torch.Tensor | None = None,
    boundary_weight: float = 1.0,
) -> torch.Tensor:
    """Mean over pixels of -sum_c w_c t_c log softmax(logits)_c.

    logits (N, C, h, w); target (N, C, h, w) fractions summing to 1 per pixel;
    class_weight (C,) or None; boundary pixels (no class fraction above 0.99) weigh
    ``boundary_weight``."""
    logp = torch.log_softmax(logits, dim=1)
    t = target if class_weight is None else target * class_weight.view(1, -1, 1, 1)
    per_px = -(t * logp).sum(dim=1)  # (N, h, w)
    if boundary_weight != 1.0:
        mixed = target.amax(dim=1) < 0.99
        per_px = per_px * (1.0 + (boundary_weight - 1.0) * mixed.to(per_px.dtype))
    return per_px.mean()


def photometric(x: torch.Tensor, gen: np.random.Generator, *, strength: float) -> torch.Tensor:
    """Per-image random gain (x exp(U(-s, s))), per-channel tint (x (1 + U(-s/4, s/4)))
    and gamma (exp(U(-s/2, s/2))) on a batch (N, 3, h, w) in [0, 1]; s = strength.
    strength 0: unchanged."""
    if strength <= 0:
        return x
    n = x.shape[0]
    gain = np.exp(gen.uniform(-strength, strength, (n, 1, 1, 1)))
    tint = 1.0 + gen.uniform(-strength / 4, strength / 4, (n, 3, 1, 1))
    gamma = np.exp(gen.uniform(-strength / 2, strength / 2, (n, 1, 1, 1)))
    f = lambda a: torch.from_numpy(a.astype(np.float32))  # noqa: E731
    return (x.clamp(0, 1) ** f(gamma) * f(gain) * f(tint)).clamp(0, 1)


def foreground_boxes(t: np.ndarray) -> np.ndarray:
    """(N, 4) int (u0, v0, u1, v1) bounding box (exclusive end) of every sample's non-
    background pixels; t (N, C, h, w) soft targets. A sample without foreground: the
    whole image."""
    fg = t[:, 0] < TARGET_SCALE
    n, h, w = fg.shape
    out = np.tile(np.array([0, 0, w, h]), (n, 1))
    for i in range(n):
        vs, us = np.nonzero(fg[i])
        if len(us):
            out[i] = [us.min(), vs.min(), us.max() + 1, vs.max() + 1]
    return out


def crop_windows(
    boxes: np.ndarray,
    crop: tuple[int, int],
    size: tuple[int, int],
    gen: np.random.Generator,
    *,
    p_random: float = 0.25,
) -> np.ndarray:
    """(N, 2) int top-left (u, v) of a crop (cw, ch) inside an image (w, h) per sample:
    centred on the sample's foreground box with a jitter of a quarter crop, or (with
    probability ``p_random``) anywhere, so the background far from the objects is seen
    too."""
    cw, ch = crop
    w, h = size
    centre = 0.5 * (boxes[:, :2] + boxes[:, 2:]).astype(float)
    centre += gen.uniform(-0.25, 0.25, centre.shape) * np.array([cw, ch])
    anywhere = gen.random(len(boxes)) < p_random
    centre[anywhere] = gen.uniform(0, 1, (int(anywhere.sum()), 2)) * np.array([w, h])
    top_left = np.round(centre - 0.5 * np.array([cw, ch])).astype(int)
    return np.clip(top_left, 0, np.array([w - cw, h - ch]))
