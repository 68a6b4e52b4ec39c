"""The controller tick's inputs stacked once: the measured points of both views and the
camera matrices in use (views in :data:`~qpservo.model.camera.SIDES` order)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from qpservo.model.camera import SIDES


def points(y_peg: Mapping[str, np.ndarray], y_hole: Mapping[str, np.ndarray]) -> np.ndarray:
    """(2, 4) [px]: per view (:data:`SIDES` order) u, v of the peg then of the hole (the
    relation columns); points given with more than two entries are cut to (u, v)."""
    a, b = SIDES
    given = (y_peg[a], y_hole[a], y_peg[b], y_hole[b])
    try:
        pts = np.array(given, dtype=float)
    except ValueError:  # points of different lengths
        pts = None
    if pts is None or pts.shape != (4, 2):
        pts = np.array([np.asarray(y, float)[:2] for y in given])
    return pts.reshape(2, 4)


class Cameras(NamedTuple):
    """The matrices in use, views stacked in :data:`SIDES` order, and the parts the tick
    reads (made again only when an estimate changes)."""

    Ms: tuple[np.ndarray, ...]  # the (3, 4) matrices the stack was made from
    P2: np.ndarray  # (2, 2, 3) left blocks of the first two rows
    p3: np.ndarray  # (2, 3) left blocks of the third rows
    p3b: np.ndarray  # (2, 1, 3) the same, broadcastable against (2, 2, 1)
    m34: np.ndarray  # (2,) the third rows' last entries


def stack_cameras(Ms: tuple[np.ndarray, ...]) -> Cameras:
    Mst = np.array(Ms)  # (2, 3, 4)
    p3 = Mst[:, 2, :3]
    return Cameras(Ms, Mst[:, :2, :3], p3, p3[:, None, :], Mst[:, 2, 3])
