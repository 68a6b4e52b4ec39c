"""Learned segmentation: a small U-Net run through OpenCV's ``cv2.dnn`` (no PyTorch here).

``UNetSegmenter`` implements the ``Segmenter`` protocol of
``qpservo.perception.port_segmentation``: ``segment(image_rgb) -> {name: (H, W) bool}``.
The network is a fixed-input-size ONNX file shipped in ``qpservo/models/`` with a JSON
sidecar (class names, input size, SHA-256 of the ONNX file) and a model card (``.md``).
The image is resized to the network's input, the per-class logits are resized back to the
full image (bilinear) and each pixel takes its arg-max class, so the masks are at full
resolution and never overlap; then (``refine``, the default) each mask's edge is placed
by the image's colours within a band around it (``unet_refine``).

Model files are read from the package only; nothing is fetched.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from qpservo.errors import QPServoError
from qpservo.perception.unet_refine import refine_masks

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"

# task family -> the shipped model's file stem in MODELS_DIR
FAMILY_MODELS = {"stereo": "unet_stereo", "port": "unet_port"}
#: the classes each family's segmenter refines by chromaticity (``UNetSegmenter(chroma=)``)
CHROMA: dict[str, tuple[str, ...]] = {"stereo": ("peg",), "port": ()}
#: each family's third-colour test (``UNetSegmenter(max_residual=)``, ``unet_refine``)
MAX_RESIDUAL: dict[str, float | None] = {"stereo": 0.2, "port": None}
#: each family's brightness-weighted chromaticity unmixing (``UNetSegmenter(by_area=)``,
#: ``unet_refine.area_fraction``; the stereo loop reads it in ``segmentation.unet_segmenter``)
BY_AREA: dict[str, bool] = {"stereo": True, "port": False}


class ModelFileError(QPServoError, RuntimeError):
    """A segmentation model file is missing, corrupt or does not match its sidecar."""


@dataclass(frozen=True)
class ModelInfo:
    """The sidecar of a model file.

    classes: class names, index 0 is the background (never returned as a mask).
    input_size: (width, height) the ONNX graph was exported at [px].
    sha256: hex digest of the ONNX file.
    """

    classes: tuple[str, ...]
    input_size: tuple[int, int]
    sha256: str

    @classmethod
    def read(cls, path: Path) -> ModelInfo:
        try:
            raw = json.loads(path.read_text())
            info = cls(
                classes=tuple(str(c) for c in raw["classes"]),
                input_size=(int(raw["input_size"][0]), int(raw["input_size"][1])),
                sha256=str(raw["sha256"]),
            )
        except FileNotFoundError as exc:
            raise ModelFileError(
                f"model sidecar {path} is missing: every .onnx in {MODELS_DIR} needs a "
                "JSON beside it with classes, input_size, sha256 (qpservo train-seg writes it)"
            ) from exc
        except (ValueError, KeyError, TypeError, IndexError) as exc:
            raise ModelFileError(f"model sidecar {path} is not valid: {exc!r}") from exc
        if len(info.classes) < 2 or info.classes[0] != "background":
            raise ModelFileError(
                f"model sidecar {path}: classes must start with 'background' and name at "
                f"least one object, got {info.classes}"
            )
        return info


def sha256_of(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


class UNetSegmenter:
    """Per-pixel classes from a fixed-size ONNX U-Net through ``cv2.dnn``.

    model_path: the .onnx file; its sidecar is ``model_path.with_suffix('.json')``.
    threads: OpenCV's thread count for inference (``None``: leave OpenCV's setting).
    refine: place the masks' edges by the image's colours in a band around the network's
    boundary (``unet_refine``; sub-pixel where the network is half a network pixel off).
    chroma: the classes refined by the pixels' chromaticity, with the band reaching half
    a network pixel farther inside their masks (``unet_refine``: it takes off the network
    pixels of dark grey finger or table labelled peg); the stereo family's is ``("peg",)``.
    max_residual: a band pixel that is no blend of the object's and the background's local
    colours is not the object's (``unet_refine.object_coverage``); the stereo family's is
    0.2 (the black opening under a peg about to enter).
    by_area: the ``chroma`` classes' unmixed fraction mapped back to covered area by the
    local brightnesses (``unet_refine.area_fraction``).
    """

    def __init__(
        self,
        model_path: str | Path,
        *,
        threads: int | None = None,
        refine: bool = True,
        chroma: tuple[str, ...] = (),
        max_residual: float | None = None,
        by_area: bool = False,
    ) -> None:
        path = Path(model_path)
        if not path.is_file():
            raise ModelFileError(
                f"segmentation model {path} not found; shipped models: "
                f"{sorted(p.name for p in MODELS_DIR.glob('*.onnx'))} (train one with "
                "`qpservo train-seg --data DIR --out MODEL.onnx`)"
            )
        self.info = ModelInfo.read(path.with_suffix(".json"))
        digest = sha256_of(path)
        if digest != self.info.sha256:
            raise ModelFileError(
                f"segmentation model {path} is corrupt or was replaced: SHA-256 {digest[:12]}.. "
                f"!= {self.info.sha256[:12]}.. recorded in its sidecar"
            )
        try:
            self.net = cv2.dnn.readNetFromONNX(str(path))
        except cv2.error as exc:
            raise ModelFileError(f"cv2.dnn cannot load {path}: {exc}") from exc
        if threads is not None:
            cv2.setNumThreads(int(threads))
        self.path = path
        self.refine = bool(refine)
        self.chroma = tuple(chroma)
        self.max_residual = max_residual
        self.by_area = bool(by_area)

    @property
    def names(self) -> tuple[str, ...]:
        """The object names ``segment`` returns (the classes without the background)."""
        return self.info.classes[1:]

    @classmethod
    def for_task(cls, task, *, threads: int | None = None, refine: bool = True) -> UNetSegmenter:
        """The shipped model of the task's family (``stereo`` peg-in-hole, ``port``); the
        stereo family's refines its peg by chromaticity, with the third-colour test."""
        family = task_family(task)
        path = MODELS_DIR / f"{FAMILY_MODELS[family]}.onnx"
        if not path.is_file():
            raise ModelFileError(
                f"no shipped U-Net for the {family!r} task family ({path.name} is not in "
                f"{MODELS_DIR}); use perception.segmenter: hsv for this task"
            )
        return cls(
            path,
            threads=threads,
            refine=refine,
            chroma=CHROMA[family],
            max_residual=MAX_RESIDUAL[family],
            by_area=BY_AREA[family],
        )

    def logits(self, image_rgb: np.ndarray) -> np.ndarray:
        """Raw network output (1, C, h, w) float32 at the network's input size."""
        img = _check_rgb(image_rgb)
        w, h = self.info.input_size
        small = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
        blob = cv2.dnn.blobFromImage(small, scalefactor=1.0 / 255.0, swapRB=False)
        self.net.setInput(blob)
        return self.net.forward()

    def labels(self, image_rgb: np.ndarray) -> np.ndarray:
        """(H, W) uint8 class index per pixel at the image's full resolution: the logits
        resized bilinearly (all classes in one ``cv2.resize``), then the arg-max."""
        out = self.logits(image_rgb)[0]
        h, w = np.asarray(image_rgb).shape[:2]
        return argmax_upsampled(out, (w, h))

    def segment(self, image_rgb: np.ndarray) -> dict[str, np.ndarray]:
        """{name: (H, W) bool} for every object class of the model (disjoint)."""
        lab = self.labels(image_rgb)
        masks = {n: lab == k for k, n in enumerate(self.info.classes) if k > 0}
        if not self.refine:
            return masks
        w = lab.shape[1]
        return refine_masks(
            image_rgb,
            masks,
            band_px=self.band_px(w),
            window_px=self.window_px(w),
            chroma=self.chroma,
            inner_band_px=self.inner_band_px(w),
            chroma_window_px=self.chroma_window_px(w),
            max_residual=self.max_residual,
            by_area=self.by_area,
        )

    def band_px(self, image_width: int) -> int:
        """Half-width [px] of the refined boundary band for an image this wide: 3/4 of a
        network pixel, at least 2."""
        return max(2, round(0.75 * image_width / self.info.input_size[0]))

    def inner_band_px(self, image_width: int) -> int:
        """How far [px] the refined band reaches inside the masks of the ``chroma``
        classes: the band and half a network pixel (5 px at 640x480, 3 at 320x240)."""
        return self.band_px(image_width) + round(0.5 * image_width / self.info.input_size[0])

    def chroma_window_px(self, image_width: int) -> int:
        """The colour window [px] of the ``chroma`` classes: ``window_px`` widened by the
        deeper band on each side (17 px at 640x480, 9 at 320x240)."""
        extra = self.inner_band_px(image_width) - self.band_px(image_width)
        return self.window_px(image_width) + 2 * extra

    def window_px(self, image_width: int) -> int:
        """Side [px] of the box the local object and background colours are averaged in:
        3 network pixels + 1, at least the band's 2 band + 3 (7 at 320x240 for a 160x120
        network, 13 at 640x480). Where the network's edge is a whole network pixel off
        (a peg's lower edge against a dark background), a box spanning only the band
        takes its "object" colour from the wrongly labelled pixels."""
        scale = image_width / self.info.input_size[0]
        return max(2 * self.band_px(image_width) + 3, round(3 * scale) + 1)


def argmax_upsampled(logits: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(C, h, w) logits -> (H, W) uint8 arg-max class of the bilinearly resized logits.
    size: (W, H). Ties go to the lower class (as ``np.argmax``).

    Only the box around the network pixels that are not background is resized when the
    frame is an integer multiple of the network's size: a bilinear sample is a convex
    blend of its four neighbours, so where all four are background (class 0 larger than
    every other) so is the blend, and the box (one network pixel wider all round, so
    its edges see the same neighbours) gives the same values as the whole frame."""
    c, h, w = logits.shape
    big_w, big_h = size
    k = big_w // w
    low = np.argmax(logits, axis=0)
    if k < 1 or big_w != k * w or big_h != k * h:
        return _argmax_resized(logits, size)
    rows, cols = np.nonzero(low)
    lab = np.zeros((big_h, big_w), np.uint8)
    if len(rows) == 0:
        return lab
    r0, r1 = max(int(rows.min()) - 2, 0), min(int(rows.max()) + 3, h)
    c0, c1 = max(int(cols.min()) - 2, 0), min(int(cols.max()) + 3, w)
    box = _argmax_resized(logits[:, r0:r1, c0:c1], ((c1 - c0) * k, (r1 - r0) * k))
    # the box's outermost network pixel is only a neighbour: keep its interior
    y0, y1 = (r0 + (r0 > 0)) * k, (r1 - (r1 < h)) * k
    x0, x1 = (c0 + (c0 > 0)) * k, (c1 - (c1 < w)) * k
    lab[y0:y1, x0:x1] = box[y0 - r0 * k : y1 - r0 * k, x0 - c0 * k : x1 - c0 * k]
    return lab


def _argmax_resized(logits: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``argmax_upsampled`` of the whole array (C, h, w) -> (H, W) uint8."""
    hwc = np.ascontiguousarray(logits.transpose(1, 2, 0), np.float32)
    w, h = size
    chunks = [  # cv2.resize takes up to 4 channels at once
        cv2.resize(hwc[..., k : k + 4], (w, h), interpolation=cv2.INTER_LINEAR).reshape(h, w, -1)
        for k in range(0, hwc.shape[2], 4)
    ]
    up = np.concatenate(chunks, axis=2)
    lab = np.zeros(up.shape[:2], np.uint8)
    best = up[..., 0].copy()
    for k in range(1, up.shape[2]):
        m = up[..., k] > best
        lab[m] = k
        np.maximum(best, up[..., k], out=best)
    return lab


def task_family(task) -> str:
    """'port' for an eye-in-hand refuelling-port task, 'stereo' for peg-in-hole."""
    mode = getattr(task, "mode", None)
    if mode == "eye_in_hand" or hasattr(task, "port"):
        return "port"
    return "stereo"


def _check_rgb(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(
            f"UNetSegmenter: expected an (H, W, 3) uint8 RGB image, got {img.shape} {img.dtype}"
        )
    return np.ascontiguousarray(img)
