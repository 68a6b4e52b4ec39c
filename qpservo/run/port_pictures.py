"""The eye-in-hand run's strip of frames: what the chain saw, so a reader sees why a
lighting regime fails.

Each panel: the camera frame (as the servo got it, lighting effects included), the
segmenter's mask tinted yellow, region O filled translucent cyan, the matched contours
in green (``features: matched``), the taught region's outline in magenta; the title
gives the time, the chain's status and the match score. :class:`StripCollector` keeps
a bounded set of half-resolution frames during the run (evenly spaced, plus the first
frames the chain lost or rejected) and :func:`plot_frame_strip` draws them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from qpservo.perception.port_chain import ChainFrame

MASK_RGB = np.array([255.0, 220.0, 0.0])
REGION_RGB = np.array([0.0, 200.0, 255.0])


def draw_chain_frame(
    rgb: np.ndarray, frame: ChainFrame, desired: np.ndarray | None, *, scale: float = 1.0
) -> np.ndarray:
    """(h, w, 3) uint8: ``rgb`` (H, W, 3) with the frame's mask, region O, matched
    contours and the desired region ``desired`` (H, W) bool drawn, resized by ``scale``."""
    out = np.asarray(rgb, float).copy()
    if frame.mask is not None:
        m = frame.mask
        out[m] = 0.55 * out[m] + 0.45 * MASK_RGB
    if frame.region is not None and frame.status != "mask":
        r = frame.region
        out[r] = 0.6 * out[r] + 0.4 * REGION_RGB
    out = np.ascontiguousarray(np.clip(out, 0, 255).astype(np.uint8))
    if frame.status == "mask" and frame.region is not None:
        cs, _ = cv2.findContours(
            frame.region.astype(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE
        )
        cv2.drawContours(out, cs, -1, (0, 200, 255), 1, cv2.LINE_AA)
    for c in frame.contours:
        pts = np.round(np.asarray(c) * 16).astype(np.int32)
        cv2.polylines(out, [pts], True, (0, 255, 0), 1, cv2.LINE_AA, shift=4)
    if desired is not None:
        cs, _ = cv2.findContours(desired.astype(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(out, cs, -1, (255, 0, 255), 1, cv2.LINE_AA)
    if scale != 1.0:
        h, w = out.shape[:2]
        out = cv2.resize(out, (round(w * scale), round(h * scale)), interpolation=cv2.INTER_AREA)
    return out


def _label(t: float, frame: ChainFrame) -> str:
    score = "" if frame.score is None else f", score {frame.score:.2f}"
    return f"t = {t:.2f} s: {frame.status}{score}"


@dataclass
class StripCollector:
    """Keeps at most ``keep`` drawn frames (every ``every``-th tick, thinned by halves
    when full) and the first ``keep_lost`` lost or rejected frames. ``scale``: the
    panels' size against the camera's."""

    every: int = 3
    keep: int = 24
    keep_lost: int = 2
    scale: float = 0.5
    frames: list[tuple[float, str, np.ndarray]] = field(default_factory=list)
    lost: list[tuple[float, str, np.ndarray]] = field(default_factory=list)
    _n: int = 0

    def __call__(self, t: float, rgb, frame: ChainFrame, desired) -> None:
        k, self._n = self._n, self._n + 1
        bad = frame.status in ("lost", "rejected")
        if bad and len(self.lost) < self.keep_lost:
            self.lost.append(
                (t, _label(t, frame), draw_chain_frame(rgb, frame, desired, scale=self.scale))
            )
        if k % self.every:
            return
        self.frames.append(
            (t, _label(t, frame), draw_chain_frame(rgb, frame, desired, scale=self.scale))
        )
        if len(self.frames) > self.keep:
            self.frames = self.frames[::2]
            self.every *= 2

    def panels(self, n: int = 6) -> list[tuple[str, np.ndarray]]:
        """Up to ``n`` panels in time order: evenly spaced frames, the lost ones among
        them, and the last frame."""
        if not self.frames and not self.lost:
            return []
        room = max(1, n - len(self.lost))
        idx = np.unique(np.round(np.linspace(0, len(self.frames) - 1, room)).astype(int))
        lost_t = {t for t, _, _ in self.lost}
        chosen = [self.frames[i] for i in idx if self.frames[i][0] not in lost_t]
        return [(lab, img) for _, lab, img in sorted(chosen + self.lost, key=lambda x: x[0])]


def plot_frame_strip(path: str | Path, panels: list[tuple[str, np.ndarray]], *, title: str) -> None:
    """One row of panels (label, image) saved to ``path`` (PNG)."""
    from qpservo.run.plots import _pyplot

    plt = _pyplot()
    n = max(1, len(panels))
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 2.9), dpi=100)
    for ax, (label, img) in zip(np.atleast_1d(axes), panels, strict=False):
        ax.imshow(img)
        ax.set_title(label, fontsize=8)
        ax.set_axis_off()
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
