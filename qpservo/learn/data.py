"""A rendered segmentation dataset on disk (written by ``qpservo data render``).

Layout: ``DIR/<split>/index.jsonl`` (one JSON object per sample: ``id``, ``seed``,
``regime``, ``task``, ``view``, ``params``) and per sample ``DIR/<split>/<id>.png`` (RGB)
and ``DIR/<split>/<id>_label.png`` (uint8 class index, 0 = background); the classes are
in ``DIR/classes.json``. Splits: ``train`` and ``test`` (held out: disjoint seeds).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from qpservo.errors import QPServoError


class DatasetError(QPServoError, ValueError):
    """A dataset folder is missing or malformed (which file, what to do)."""


@dataclass(frozen=True)
class Sample:
    id: str
    seed: int
    regime: str
    record: dict
    image_path: Path
    label_path: Path

    def load(self) -> tuple[np.ndarray, np.ndarray]:
        """(H, W, 3) uint8 RGB image and (H, W) uint8 label."""
        img = cv2.imread(str(self.image_path), cv2.IMREAD_COLOR)
        lab = cv2.imread(str(self.label_path), cv2.IMREAD_UNCHANGED)
        if img is None or lab is None:
            raise DatasetError(f"cannot read sample {self.id} ({self.image_path})")
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB), lab


def read_classes(root: str | Path) -> tuple[str, ...]:
    path = Path(root) / "classes.json"
    if not path.is_file():
        raise DatasetError(f"{path} not found: is {root} a folder made by `qpservo data render`?")
    return tuple(json.loads(path.read_text()))


def read_split(root: str | Path, split: str) -> list[Sample]:
    """The samples of one split, in index order."""
    d = Path(root) / split
    index = d / "index.jsonl"
    if not index.is_file():
        raise DatasetError(f"{index} not found: render it with `qpservo data render`")
    out = []
    for n, line in enumerate(index.read_text().splitlines()):
        if not line.strip():
            continue
        try:
            r = json.loads(line)
            sid = str(r["id"])
            out.append(
                Sample(
                    sid,
                    int(r["seed"]),
                    str(r["regime"]),
                    r,
                    d / f"{sid}.png",
                    d / f"{sid}_label.png",
                )
            )
        except (ValueError, KeyError) as exc:
            raise DatasetError(f"{index}:{n + 1}: bad record ({exc!r})") from exc
    return out


def to_input(image_rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The network input of an image: (3, h, w) float32 in [0, 1], resized as the runtime
    does (``cv2.INTER_AREA``). size: (w, h)."""
    small = cv2.resize(image_rgb, size, interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(small.transpose(2, 0, 1), np.float32) / 255.0


def to_target(label: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(h, w) int64 class index at the network's size (nearest)."""
    return cv2.resize(label, size, interpolation=cv2.INTER_NEAREST).astype(np.int64)
