"""Fresh or stale: is this camera frame new information about the scene?

A camera that repeats a frame (a dropped frame re-sent by a driver, a frozen stream, a
frame older than the last one arriving late) gives an image the loop has seen before while
the robot has moved on. Learning from it pairs an old image point with the robot's new
position, which corrupts the online camera estimate. :class:`FrameGate` keeps a digest of
the recent frames of each view with the tracked point's kinematic position when each was
first seen; a frame whose digest was seen before, while the point has since moved more
than ``moved_m``, is *stale*. An identical frame of a still scene is not stale (nothing
changed). Frames are compared byte for byte (CRC-32), which is exact for a repeated frame:
two genuine frames of a moving scene differ, and a real sensor's noise makes every genuine
frame unique.
"""

from __future__ import annotations

import zlib
from collections import OrderedDict
from collections.abc import Mapping

import numpy as np


class FrameGate:
    """Per view, which frames are repeats of earlier ones (see the module docstring).

    ``moved_m``: how far the point must have moved [m] for a repeated frame to be stale;
    ``history``: how many recent frames per view are remembered."""

    def __init__(self, *, moved_m: float = 5e-4, history: int = 30) -> None:
        if not moved_m > 0 or history < 1:
            raise ValueError("moved_m must be positive and history at least 1")
        self.moved_m, self.history = float(moved_m), int(history)
        self._seen: dict[str, OrderedDict[tuple[int, tuple[int, ...]], np.ndarray]] = {}
        self.stale_frames = 0  # stale (view, frame) pairs so far

    def stale(self, images: Mapping[str, np.ndarray], p: np.ndarray) -> dict[str, bool]:
        """``{side: True if the frame is a stale repeat}``; ``p`` (3,) the point now [m]."""
        p = np.asarray(p, float)
        out = {}
        for side, img in images.items():
            a = np.ascontiguousarray(img)
            key = (zlib.crc32(a.data), a.shape)
            seen = self._seen.setdefault(side, OrderedDict())
            p_then = seen.get(key)
            out[side] = p_then is not None and float(np.linalg.norm(p - p_then)) > self.moved_m
            if p_then is None:
                seen[key] = p.copy()
                if len(seen) > self.history:
                    seen.popitem(last=False)
            self.stale_frames += out[side]
        return out
