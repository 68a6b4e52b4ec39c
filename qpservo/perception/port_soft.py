"""The hinge's angle from a U-Net's probability (the chain's ``perception.soft``).

A hard mask moves in whole pixels: the port's small hinge (~6 % of its edges, a few
pixels at 320x240) keeps the same pixels over a turn of a degree or more, so the
template matched to it reads the same angle (measured: a 1 deg yaw read as 0.05 deg on
the true mask, and as 0 deg on the U-Net's mask). The network's probability, its logits
resized bilinearly and soft-maxed, moves continuously with the image. But where the
network is unsure (saturated metal under bright light) its 0.5 level is not the port's
edge, which biases the matched scale, i.e. the depth. So each stage reads what it reads
well: position and scale from the hard (edge-refined) mask's match, the angle from a
second template, built from the taught probability, tracked on the probability from the
hard match's pose; the hard match's contours are turned by the difference about their
reference point.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import cv2
import numpy as np

from qpservo.perception.shape_match import Match, ShapeModel
from qpservo.perception.shape_match.region import Region

#: the soft track: +- this [px] / [deg] around the hard match's pose
SOFT_WINDOW_PX = 4.0
SOFT_ANGLE_WINDOW_DEG = 4.0


def port_masks(segmenter: Any, rgb: np.ndarray, name: str = "port_top"):
    """(hard mask (H, W) bool, probability (H, W) float in [0, 1]) from one forward pass
    of a U-Net: the hard mask as ``segmenter.segment`` gives it (arg-max, then refined
    by the image's colours when the segmenter refines), the probability as the softmax
    of the bilinearly resized logits."""
    from qpservo.perception.unet import argmax_upsampled
    from qpservo.perception.unet_refine import refine_masks

    logits = np.asarray(segmenter.logits(rgb), np.float32)[0]  # (C, h, w)
    classes = list(segmenter.info.classes)
    h, w = np.asarray(rgb).shape[:2]
    lab = argmax_upsampled(logits, (w, h))
    masks = {n: lab == k for k, n in enumerate(classes) if k > 0}
    if getattr(segmenter, "refine", False):
        masks = refine_masks(rgb, masks, band_px=segmenter.band_px(w))
    up = np.stack([cv2.resize(c, (w, h), interpolation=cv2.INTER_LINEAR) for c in logits])
    e = np.exp(up - up.max(axis=0))
    return np.asarray(masks[name], bool), np.asarray(e[classes.index(name)] / e.sum(axis=0))


def _u8(x: np.ndarray) -> np.ndarray:
    return np.round(255.0 * np.clip(x, 0.0, 1.0)).astype(np.uint8)


def turned(m: Match, delta_deg: float) -> Match:
    """The match with its contours turned by ``delta_deg`` about its reference point
    (x, y) [px] (x right, y down, as the matcher's angle)."""
    a = np.radians(delta_deg)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    c = np.array([m.x, m.y])

    def turn(p: np.ndarray) -> np.ndarray:
        return (p - c) @ R.T + c

    region = Region(tuple(turn(p) for p in m.region.outer), tuple(turn(p) for p in m.region.holes))
    angle = None if m.angle_deg is None else m.angle_deg + delta_deg
    return replace(
        m,
        angle_deg=angle,
        axis_angle_deg=m.axis_angle_deg + delta_deg,
        contour=tuple(turn(p) for p in m.contour),
        region=region,
    )


class SoftAngle:
    """The angle correction of a hard match from the probability (module docstring)."""

    def __init__(self, prob: np.ndarray, hard: Match, *, scale_range, options: dict):
        """``prob`` (H, W) the taught view's probability; ``hard`` its hard match."""
        self.model = ShapeModel.from_mask(prob, scale_range=tuple(scale_range))
        self.options = options
        found = self.model.find(_u8(prob), **options)
        if not found or found[0].angle_deg is None or hard.angle_deg is None:
            self.offset = None  # no orientation to read: matches are left as they are
        else:
            self.offset = found[0].angle_deg - hard.angle_deg

    def correct(self, hard: Match, prob: np.ndarray) -> tuple[Match, float | None]:
        """(the hard match turned to the probability's angle, the turn [deg] or None
        when the probability gave no match: then the hard match unchanged)."""
        if self.offset is None or hard.angle_deg is None:
            return hard, None
        start = replace(hard, angle_deg=hard.angle_deg + self.offset)
        found = self.model.track(
            _u8(prob),
            start,
            window_px=SOFT_WINDOW_PX,
            angle_window_deg=SOFT_ANGLE_WINDOW_DEG,
            **self.options,
        )
        if not found or found[0].angle_deg is None:
            return hard, None
        delta = found[0].angle_deg - self.offset - hard.angle_deg
        return turned(hard, delta), delta
