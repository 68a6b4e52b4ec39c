"""The small U-Net (PyTorch; the ``train`` extra). Four levels, ``base`` channels doubling
per level (8-16-32-64: 121 k parameters for 3 classes), 2x max-pool down, 2x transposed
convolution up, skip concatenation. The input's sides must be multiples of 8; exported at a
fixed size (``cv2.dnn`` refuses dynamic shapes)."""

from __future__ import annotations

import torch
from torch import nn


def _block(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
        nn.Conv2d(cout, cout, 3, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class UNet(nn.Module):
    def __init__(self, n_classes: int, *, base: int = 8) -> None:
        super().__init__()
        c = [base, 2 * base, 4 * base, 8 * base]
        self.down = nn.ModuleList([_block(3, c[0]), _block(c[0], c[1]), _block(c[1], c[2])])
        self.bottom = _block(c[2], c[3])
        self.up = nn.ModuleList(
            [nn.ConvTranspose2d(c[k + 1], c[k], 2, stride=2) for k in (2, 1, 0)]
        )
        self.dec = nn.ModuleList([_block(2 * c[k], c[k]) for k in (2, 1, 0)])
        self.head = nn.Conv2d(c[0], n_classes, 1)
        self.pool = nn.MaxPool2d(2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (N, 3, H, W) in [0, 1] -> logits (N, C, H, W)."""
        skips = []
        for blk in self.down:
            x = blk(x)
            skips.append(x)
            x = self.pool(x)
        x = self.bottom(x)
        for up, dec, skip in zip(self.up, self.dec, reversed(skips), strict=True):
            x = dec(torch.cat([up(x), skip], dim=1))
        return self.head(x)


def n_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
