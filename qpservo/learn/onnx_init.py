"""Start a training run from a shipped ONNX model (PyTorch + onnx; the ``train`` extra).

The TorchScript export folds each BatchNorm into the convolution before it, so the ONNX
graph holds, per ``Conv``, a weight and a bias. Loading them back: the convolution takes
the folded weight and its BatchNorm becomes the identity plus the folded bias (running
mean 0, running variance 1, scale sqrt(1 + eps), shift = bias). A run started this way
keeps the BatchNorms in eval mode (``freeze_batchnorm``): their batch statistics would
otherwise replace the identity on the first step.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from qpservo.learn.net import UNet


class OnnxInitError(RuntimeError):
    """An ONNX file does not fit the U-Net it should initialise (which file, why)."""


def _forward_order(model: UNet) -> list[tuple[Any, Any]]:
    """The model's convolutions in forward order, each with the BatchNorm after it (or
    None)."""

    def block(seq: Any) -> list:
        return [(seq[0], seq[1]), (seq[3], seq[4])]

    out: list[tuple[Any, Any]] = []
    for blk in model.down:
        out += block(blk)
    out += block(model.bottom)
    for up, dec in zip(model.up, model.dec, strict=True):
        out += [(up, None), *block(dec)]
    return out + [(model.head, None)]


def load_onnx_weights(model: UNet, path: str | Path) -> UNet:
    """Copy the (folded) weights of the ONNX file at ``path`` into ``model`` in place."""
    import onnx
    from onnx import numpy_helper

    graph = onnx.load(str(path)).graph
    init = {i.name: numpy_helper.to_array(i) for i in graph.initializer}
    nodes = [n for n in graph.node if n.op_type in ("Conv", "ConvTranspose")]
    targets = _forward_order(model)
    if len(nodes) != len(targets):
        raise OnnxInitError(
            f"{path}: {len(nodes)} convolutions, the U-Net (base "
            f"{model.head.in_channels}) has {len(targets)}: not this architecture"
        )
    with torch.no_grad():
        for node, (conv, bn) in zip(nodes, targets, strict=True):
            w, b = (np.array(init[name], np.float32) for name in node.input[1:3])
            if tuple(w.shape) != tuple(conv.weight.shape):
                raise OnnxInitError(
                    f"{path}: {node.name} weight {w.shape} != {tuple(conv.weight.shape)} "
                    "(another base width or class count?)"
                )
            conv.weight.copy_(torch.from_numpy(w))
            if bn is None:
                conv.bias.copy_(torch.from_numpy(b))
            else:
                bn.running_mean.zero_()
                bn.running_var.fill_(1.0)
                bn.weight.fill_(float(np.sqrt(1.0 + bn.eps)))
                bn.bias.copy_(torch.from_numpy(b))
    return model


def freeze_batchnorm(model: nn.Module) -> None:
    """Put every BatchNorm in eval mode (fixed statistics; scale and shift still learn)."""
    for m in model.modules():
        if isinstance(m, nn.BatchNorm2d):
            m.train(False)  # fixed statistics (nn.Module.eval)
