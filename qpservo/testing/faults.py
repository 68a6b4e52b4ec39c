"""Fault injection from outside the loop: a proxy around any world backend.

``FaultyWorld(world, faults)`` behaves as ``world`` (every attribute is passed through) but
its ``capture()`` returns the images with the faults applied, so the controller meets a
blackout, an occluder, a frozen or repeating stream, noise or a lighting change exactly as
it would from a real camera driver. Faults are timed from the start of the episode or from
the start of a phase (``At("alignment", 1.0)``): the episode loop calls
``phase_started(name, t)`` on its world when a phase begins, and the proxy keeps the times.

The proxy also measures what the safety criteria need, from the world's ground truth when
it has one (``truth()``, a simulator; nothing is given to the controller): the largest
realised speed of the tracked point between two frames (``max_peg_speed_m_s``).

Example::

    from qpservo.testing.faults import At, Blackout, FaultyWorld
    report = run_episode("tasks/cylinder.yaml", out_dir="runs/f",
                         wrap=lambda w: FaultyWorld(w, [Blackout(At("approach", 1.0), 15)]))

Every random draw takes the fault's ``seed``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

SIDES = ("left", "right")


@dataclass(frozen=True)
class At:
    """A time ``offset_s`` [s] after the start of ``phase`` (None: of the episode)."""

    phase: str | None = None
    offset_s: float = 0.0


class Fault:
    """A fault over a window of frames. Subclasses override :meth:`apply`.

    ``at``: when it starts; ``frames``: how many frames it lasts (None: to the end);
    ``views``: the views it affects."""

    name = "fault"

    def __init__(self, at: At, frames: int | None, views: tuple[str, ...] = SIDES) -> None:
        self.at, self.frames, self.views = at, frames, tuple(views)
        self.start_frame: int | None = None  # the frame index it began at

    def active(self, frame: int, t: float, phase_starts: dict[str, float]) -> bool:
        if self.start_frame is None:
            base = 0.0 if self.at.phase is None else phase_starts.get(self.at.phase)
            if base is None or t < base + self.at.offset_s:
                return False
            self.start_frame = frame
        return self.frames is None or frame < self.start_frame + self.frames

    def apply(self, side: str, image: np.ndarray, frame: int, world: FaultyWorld) -> np.ndarray:
        raise NotImplementedError


class Blackout(Fault):
    """The view delivers black frames (lens cap, cable glitch)."""

    name = "blackout"

    def apply(self, side, image, frame, world):
        return np.zeros_like(image)


class Occluder(Fault):
    """A grey rectangle ``size_px`` (w, h) over the peg's true image position (or at
    ``centre_px``), e.g. a hand passing in front of the camera."""

    name = "occluder"

    def __init__(self, at, frames, *, size_px=(80, 80), centre_px=None, views=SIDES) -> None:
        super().__init__(at, frames, views)
        self.size_px, self.centre_px = size_px, centre_px

    def apply(self, side, image, frame, world):
        if self.centre_px is not None:
            cu, cv = self.centre_px
        else:
            cu, cv = world.truth().peg_px[side]
        w, h = self.size_px
        out = image.copy()
        v0, u0 = max(0, int(cv - h / 2)), max(0, int(cu - w / 2))
        out[v0 : max(0, int(cv + h / 2)), u0 : max(0, int(cu + w / 2))] = 128
        return out


class Freeze(Fault):
    """The stream freezes: the frame at the start is delivered again for ``frames``."""

    name = "freeze"

    def apply(self, side, image, frame, world):
        return world.output_history[self.start_frame - 1][side]


class RepeatFrames(Fault):
    """Each frame is, with probability ``p``, the previous delivered frame again."""

    name = "repeat"

    def __init__(self, p: float, *, seed: int = 0, views=SIDES) -> None:
        super().__init__(At(), None, views)
        self.p, self.rng = float(p), np.random.default_rng(seed)

    def apply(self, side, image, frame, world):
        if frame > 0 and self.rng.random() < self.p:
            return world.output_history[frame - 1][side]
        return image


class Noise(Fault):
    """Gaussian pixel noise of ``sigma`` grey levels."""

    name = "noise"

    def __init__(self, sigma: float, *, seed: int = 0, views=SIDES) -> None:
        super().__init__(At(), None, views)
        self.sigma, self.rng = float(sigma), np.random.default_rng(seed)

    def apply(self, side, image, frame, world):
        noisy = image + self.rng.normal(0.0, self.sigma, image.shape)
        return np.clip(noisy, 0, 255).astype(np.uint8)


class Brightness(Fault):
    """Brightness scaled by ``factor`` from ``at`` on."""

    name = "brightness"

    def __init__(self, at: At, factor: float, *, views=SIDES) -> None:
        super().__init__(at, None, views)
        self.factor = float(factor)

    def apply(self, side, image, frame, world):
        return np.clip(image * self.factor, 0, 255).astype(np.uint8)


class Flicker(Fault):
    """Exposure flicker: each frame scaled by ``1 + U(-amplitude, amplitude)``."""

    name = "flicker"

    def __init__(self, amplitude: float, *, seed: int = 0, views=SIDES) -> None:
        super().__init__(At(), None, views)
        self.amplitude, self.rng = float(amplitude), np.random.default_rng(seed)

    def apply(self, side, image, frame, world):
        k = 1.0 + self.rng.uniform(-self.amplitude, self.amplitude)
        return np.clip(image * k, 0, 255).astype(np.uint8)


@dataclass
class _Speed:
    last: tuple[float, np.ndarray] | None = None
    max_m_s: float = 0.0
    series: list[tuple[float, float]] = field(default_factory=list)


class FaultyWorld:
    """``world`` with ``faults`` applied to its images (see the module docstring)."""

    def __init__(self, world: Any, faults: list[Fault]) -> None:
        self._world = world
        self.faults = list(faults)
        self.phase_starts: dict[str, float] = {}
        self.output_history: list[dict[str, np.ndarray]] = []
        self.faulty_frames = 0  # frames where a fault changed an image
        self._speed = _Speed()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._world, name)

    def phase_started(self, name: str, t: float) -> None:
        self.phase_starts.setdefault(name, t)
        inner = getattr(self._world, "phase_started", None)
        if callable(inner):
            inner(name, t)

    @property
    def peg_speeds(self) -> list[tuple[float, float]]:
        """(time [s], realised speed of the tracked point [m/s]) per frame (truth)."""
        return self._speed.series

    @property
    def max_peg_speed_m_s(self) -> float:
        """Largest realised speed of the tracked point between two frames [m/s] (truth)."""
        return self._speed.max_m_s

    def _measure_speed(self, t: float) -> None:
        truth = getattr(self._world, "truth", None)
        if not callable(truth):
            return
        p = np.asarray(truth().peg_point, float)
        last = self._speed.last
        if last is not None and t > last[0]:
            v = float(np.linalg.norm(p - last[1]) / (t - last[0]))
            self._speed.max_m_s = max(self._speed.max_m_s, v)
            self._speed.series.append((t, v))
        self._speed.last = (t, p)

    def capture(self) -> tuple[np.ndarray, np.ndarray]:
        t = float(self._world.now())
        for fault in self.faults:
            hook = getattr(fault, "before_capture", None)
            if hook is not None:
                hook(self, t)
        left, right = self._world.capture()
        self._measure_speed(t)
        frame = len(self.output_history)
        out = {"left": left, "right": right}
        changed = False
        for fault in self.faults:
            if not fault.active(frame, t, self.phase_starts):
                continue
            for side in fault.views:
                out[side] = fault.apply(side, out[side], frame, self)
            changed = True
        self.faulty_frames += changed
        self.output_history.append(out)
        if len(self.output_history) > 64:  # keep memory bounded (faults look back briefly)
            self.output_history[len(self.output_history) - 65] = {}
        return out["left"], out["right"]


class CameraBump(Fault):
    """At ``at``, the world's camera ``side`` is panned by ``pan_deg`` and/or shifted by
    ``shift_m`` (3,) [m], once: the camera really moves (the images and the world's truth
    follow). Needs a backend with ``move_camera(side, pan_deg=, shift_m=)`` (the simulator)."""

    name = "camera_bump"

    def __init__(self, at: At, side: str, *, pan_deg: float = 0.0, shift_m=(0.0, 0.0, 0.0)):
        super().__init__(at, 1, (side,))
        self.side, self.pan_deg, self.shift_m = side, float(pan_deg), tuple(shift_m)
        self.applied_at_s: float | None = None

    def before_capture(self, world: FaultyWorld, t: float) -> None:
        frame = len(world.output_history)
        if self.applied_at_s is None and self.active(frame, t, world.phase_starts):
            world.move_camera(self.side, pan_deg=self.pan_deg, shift_m=self.shift_m)
            self.applied_at_s = t

    def apply(self, side, image, frame, world):
        return image  # the motion is in the world; the images show it after the move
