"""The fixture opening's rim measured by area along the pixel grid
(``subpixel.area_edge_points``: red excess, zero for any grey), for the opening's
homography, the selection's plane and the hole point.

Why (measured, docs/precision.md): ``subpixel.refine_contour`` finds the 50 % crossing
of a free-brightness unmixing of (inside, outside) colours along the contour's normal. At
the fixture's rim the render puts a third colour between the red top and the dark inside
(the lining's lit top, ~0.3 mm), which that unmixing reads as the opening: the crossing
moves 0.15-0.4 px into the red on the edges where the lining shows. The opening's
homography, fitted to those points, is then bent (its corners 0.2-0.5 px off their true
images), and with it the peg's bottom-face fit (``peg_projective``) and the hole point,
in opposite directions in the two views.
"""

from __future__ import annotations

import numpy as np

from qpservo.perception.segmentation import contours_of
from qpservo.perception.subpixel import area_edge_points


def _by_area(rim: np.ndarray, image: np.ndarray, min_ok: float) -> np.ndarray | None:
    """The rim's points with a clear edge, measured by area, in order; None when fewer
    than ``min_ok`` of them have one."""
    pts, ok = area_edge_points(rim, image, "hole", inward=-1.0)
    return pts[ok] if len(pts) >= 8 and ok.mean() >= min_ok else None


def area_rim(mask: np.ndarray, image: np.ndarray, *, min_ok: float = 0.6) -> np.ndarray | None:
    """The fixture opening's rim (M, 2) [px] by area (``area_edge_points``): the largest
    inner contour of the fixture's (H, W) bool ``mask``, only its points with a clear edge,
    in contour order; None when there is no opening or fewer than ``min_ok`` of its points
    have one (the caller keeps its own rim)."""
    _, inner = contours_of(mask)
    return _by_area(inner[0], image, min_ok) if inner else None


def area_refined(rim: np.ndarray, image: np.ndarray, *, min_ok: float = 0.6) -> np.ndarray:
    """The opening's rim contour (M, 2) [px] re-measured by area (its points with a clear
    edge, in order), or ``rim`` itself when fewer than ``min_ok`` of them have one."""
    got = _by_area(rim, image, min_ok)
    return rim if got is None else got
