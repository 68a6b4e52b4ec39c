"""Two real cameras as a :class:`~qpservo.interfaces.StereoCamera` over OpenCV.

A stereo pair is taken as OpenCV recommends for several cameras: ``grab()`` on both (fast,
no decoding, so the two exposures are close in time), then ``retrieve()`` on both. Each
grab is timed on the host clock; a pair is refused, never silently repeated, when

* a grab or a retrieve fails (a camera unplugged, a stream dropped),
* a grab takes longer than ``max_grab_time_s`` (a frozen stream),
* the two grabs end more than ``max_grab_skew_s`` apart (the views would not show the
  same instant),
* a camera's own timestamp (``CAP_PROP_POS_MSEC``, when the backend reports one) does not
  advance (the driver handed back the frame it gave last time).

A refused pair raises :class:`CameraLost`, an :class:`~qpservo.run.measurement.EpisodeAbort`:
the episode stops the arm and ends as failed with the reason. Images are returned RGB.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from qpservo.errors import QPServoError
from qpservo.model.camera import SIDES
from qpservo.run.measurement import EpisodeAbort
from qpservo.settings.hardware import CameraDevice


class CameraLost(EpisodeAbort):
    """A stereo pair could not be taken (failed, slow, out of sync or repeated grab)."""


class CameraSetupError(QPServoError, ValueError):
    """A camera does not open or does not give the configured image size."""


class StereoVideo:
    """``capture() -> (left, right)``, each (H, W, 3) uint8 RGB.

    ``video_capture(source) -> cap``: ``cv2.VideoCapture`` by default (a test passes a
    double); ``now``: the host clock [s]."""

    def __init__(
        self,
        devices: Mapping[str, CameraDevice],
        image_size: tuple[int, int],
        *,
        max_grab_skew_s: float,
        max_grab_time_s: float,
        video_capture: Callable[[Any], Any] | None = None,
        now: Callable[[], float] = time.monotonic,
    ) -> None:
        import cv2

        self._cv2 = cv2
        self.devices = dict(devices)
        self._size = (int(image_size[0]), int(image_size[1]))
        self.max_skew_s, self.max_grab_s = max_grab_skew_s, max_grab_time_s
        self.now = now
        self.caps: dict[str, Any] = {}
        self.pairs = 0
        self.last_skew_s = 0.0
        self._last_stamp: dict[str, float] = {}
        factory = video_capture or cv2.VideoCapture
        try:
            for side in SIDES:
                self.caps[side] = self._open(factory, side)
        except Exception:
            self.close()
            raise

    def _open(self, factory: Callable[[Any], Any], side: str) -> Any:
        src = self.devices[side].source
        cap = factory(src)
        if not cap.isOpened():
            raise CameraSetupError(
                f"camera {side!r} (source {src!r}) did not open; check hardware.cameras."
                f"{side}.source (a device index such as 0, or a URL)"
            )
        cv2 = self._cv2
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, self._size[0])
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self._size[1])
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # the newest frame, not a queued old one
        return cap

    @property
    def image_size(self) -> tuple[int, int]:
        return self._size

    def capture(self) -> tuple[np.ndarray, np.ndarray]:
        done: dict[str, float] = {}
        for side in SIDES:
            t0 = self.now()
            ok = self.caps[side].grab()
            done[side] = t1 = self.now()
            if not ok:
                raise CameraLost(f"camera {side!r}: grab failed (disconnected or stream ended)")
            if t1 - t0 > self.max_grab_s:
                raise CameraLost(
                    f"camera {side!r}: grab took {t1 - t0:.3f} s > {self.max_grab_s:g} s"
                )
        self.last_skew_s = abs(done["left"] - done["right"])
        if self.last_skew_s > self.max_skew_s:
            raise CameraLost(
                f"stereo pair out of sync: grabs {self.last_skew_s * 1e3:.1f} ms apart "
                f"> {self.max_skew_s * 1e3:g} ms (hardware.max_grab_skew_s)"
            )
        images = [self._retrieve(side) for side in SIDES]
        self.pairs += 1
        return images[0], images[1]

    def _retrieve(self, side: str) -> np.ndarray:
        cap, cv2 = self.caps[side], self._cv2
        stamp = float(cap.get(cv2.CAP_PROP_POS_MSEC) or 0.0)
        last = self._last_stamp.get(side)
        if stamp > 0 and last is not None and stamp <= last:
            raise CameraLost(
                f"camera {side!r}: the frame's timestamp {stamp:.1f} ms did not advance "
                f"(last {last:.1f} ms): the driver repeated a frame"
            )
        ok, frame = cap.retrieve()
        if not ok or frame is None:
            raise CameraLost(f"camera {side!r}: retrieve failed after a good grab")
        h, w = frame.shape[:2]
        if (w, h) != self._size or frame.ndim != 3 or frame.shape[2] != 3:
            raise CameraSetupError(
                f"camera {side!r} gives {w}x{h} images with shape {frame.shape}, not the "
                f"configured {self._size[0]}x{self._size[1]} colour images; set "
                "scene.camera.width/height (or --image-size) to what the camera delivers"
            )
        if stamp > 0:
            self._last_stamp[side] = stamp
        return np.ascontiguousarray(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))

    def close(self) -> None:
        for cap in self.caps.values():
            cap.release()
        self.caps = {}
