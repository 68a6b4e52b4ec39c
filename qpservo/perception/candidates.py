"""AKAZE corner candidates inside each object's mask (the paper's point extractor).

The candidates are what a selector chooses among. They are returned as (N, 2)
float64 arrays of (u, v), de-duplicated (points closer than ``dedup_px`` merge,
keeping the strongest) and sorted by (v, u) so the list a prompt shows is stable.
"""

from __future__ import annotations

import cv2
import numpy as np

from qpservo.settings import PerceptionSettings

if not hasattr(cv2, "AKAZE_create"):  # pragma: no cover - depends on the installed OpenCV
    raise ImportError(
        "this OpenCV build has no cv2.AKAZE_create (OpenCV 5 moved it); "
        "install opencv-python-headless>=4.10,<5"
    )


def akaze_keypoints(
    gray: np.ndarray, mask: np.ndarray | None = None, *, threshold: float = 1e-4
) -> tuple[np.ndarray, np.ndarray]:
    """AKAZE keypoints of a (H, W) uint8 image -> ((N, 2) points (u, v), (N,) responses)."""
    if gray.ndim != 2 or gray.dtype != np.uint8:
        raise ValueError(f"akaze_keypoints: expected (H, W) uint8, got {gray.shape} {gray.dtype}")
    det = cv2.AKAZE_create(threshold=threshold)  # type: ignore[attr-defined]  # not in cv2 stubs
    m = None if mask is None else mask.astype(np.uint8) * 255
    kps = det.detect(gray, m)
    if not kps:
        return np.zeros((0, 2)), np.zeros(0)
    pts = np.array([k.pt for k in kps], np.float64)
    resp = np.array([k.response for k in kps], np.float64)
    return pts, resp


def dedup_sort(points: np.ndarray, responses: np.ndarray, *, min_dist_px: float) -> np.ndarray:
    """Greedy non-maximum merge (strongest first) then sort by (v, u). Returns (K, 2)."""
    if len(points) == 0:
        return np.zeros((0, 2))
    order = np.argsort(-responses, kind="stable")
    kept: list[np.ndarray] = []
    for i in order:
        p = points[i]
        if all(np.hypot(*(p - q)) >= min_dist_px for q in kept):
            kept.append(p)
    out = np.array(kept)
    return out[np.lexsort((out[:, 0], out[:, 1]))]


def object_candidates(
    image: np.ndarray, mask: np.ndarray, settings: PerceptionSettings
) -> np.ndarray:
    """AKAZE candidates of one object: image (H, W, 3) uint8 RGB, mask (H, W) bool -> (K, 2).

    The mask is dilated by ``mask_dilate_px`` so corners on the silhouette are kept;
    at most ``max_candidates`` (strongest) survive.
    """
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    m: np.ndarray = mask.astype(np.uint8)
    if settings.mask_dilate_px > 0:
        k = 2 * settings.mask_dilate_px + 1
        m = cv2.dilate(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    pts, resp = akaze_keypoints(gray, m.astype(bool), threshold=settings.akaze_threshold)
    if len(pts) > settings.max_candidates:
        top = np.argsort(-resp, kind="stable")[: settings.max_candidates]
        pts, resp = pts[top], resp[top]
    return dedup_sort(pts, resp, min_dist_px=settings.dedup_px)


def format_candidates(points: np.ndarray) -> str:
    """The paper's listing: 'u=363.00, v=128.00 u=314.00, v=140.00 ...'."""
    return " ".join(f"u={u:.2f}, v={v:.2f}" for u, v in np.asarray(points, float).reshape(-1, 2))
