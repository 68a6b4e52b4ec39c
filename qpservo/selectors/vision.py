"""What a vision model sees: a view, cropped and scaled, with numbered points drawn.

``annotated_view(image, points, max_side_px=...)`` returns the picture (RGB uint8,
longest side at most ``max_side_px``: the region around the points, or with
``crop=False`` the whole view downscaled) with each listed point drawn as a dot and
its number, in the object's colour; ``image_part`` wraps a picture as an OpenAI
``image_url`` content part (base64 PNG data URL). Points stay in full-resolution
pixels everywhere else: the picture only shows them.
"""

from __future__ import annotations

import base64
import hashlib
from collections.abc import Sequence
from typing import Any

import numpy as np

# dot / label colours (RGB) per object; white halo under the text for contrast
COLORS = {"peg": (255, 255, 0), "hole": (0, 200, 255)}


def view_window(
    shape: tuple[int, ...],
    uv: np.ndarray,
    *,
    max_side_px: int,
    crop: bool = True,
    margin: float = 0.6,
    max_zoom: float = 4.0,
) -> tuple[int, int, int, int, float]:
    """The part of the view a picture shows: (x0, y0, x1, y1) [px, full size] and the
    scale s (picture px per view px). With ``crop``: the box around the points ``uv``
    (K, 2), grown by ``margin`` of its size (at least 24 px), zoomed so its longest
    side is ``max_side_px`` (at most ``max_zoom`` times); else the whole view, shrunk."""
    h, w = shape[:2]
    x0, y0, x1, y1 = 0, 0, w, h
    if crop and len(uv):
        lo, hi = np.min(uv, axis=0), np.max(uv, axis=0)
        pad = np.maximum(24.0, margin * (hi - lo).max())
        x0, y0 = (max(0, int(np.floor(c - pad))) for c in lo)
        x1, y1 = int(min(w, np.ceil(hi[0] + pad))), int(min(h, np.ceil(hi[1] + pad)))
    side = max(x1 - x0, y1 - y0)
    s = float(max_side_px) / side
    s = min(s, max_zoom) if crop else min(s, 1.0)
    return x0, y0, x1, y1, s


def annotated_view(
    image: np.ndarray,
    points: Sequence[tuple[int, str, tuple[float, float]]],
    *,
    max_side_px: int = 512,
    crop: bool = True,
) -> np.ndarray:
    """The view with ``points`` [(number, object, (u, v) [px, full size])] drawn and
    numbered; (h, w, 3) uint8 with max(h, w) <= max_side_px. With ``crop`` the picture
    shows the region around the points (see :func:`view_window`), so the numbers of
    close points stay legible."""
    import cv2

    uv = np.array([p[2] for p in points], float).reshape(-1, 2)
    x0, y0, x1, y1, s = view_window(image.shape, uv, max_side_px=max_side_px, crop=crop)
    part = np.ascontiguousarray(image[y0:y1, x0:x1])
    size = (max(1, int(round((x1 - x0) * s))), max(1, int(round((y1 - y0) * s))))
    interp = cv2.INTER_AREA if s < 1 else cv2.INTER_CUBIC
    pic = cv2.resize(part, size, interpolation=interp) if s != 1 else part.copy()
    font, scale = cv2.FONT_HERSHEY_SIMPLEX, 0.4
    for number, obj, (u, v) in points:
        x, y = int(round((u - x0) * s)), int(round((v - y0) * s))
        color = COLORS.get(obj, (255, 255, 255))
        cv2.circle(pic, (x, y), 3, (0, 0, 0), -1, cv2.LINE_AA)
        cv2.circle(pic, (x, y), 2, color, -1, cv2.LINE_AA)
        org = (x + 4, y - 4)
        cv2.putText(pic, str(number), org, font, scale, (0, 0, 0), 2, cv2.LINE_AA)
        cv2.putText(pic, str(number), org, font, scale, color, 1, cv2.LINE_AA)
    return pic


def png_bytes(picture: np.ndarray) -> bytes:
    """PNG encoding of an RGB uint8 picture."""
    import cv2

    ok, buf = cv2.imencode(".png", cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError("could not encode the picture as PNG")
    return buf.tobytes()


def image_part(picture: np.ndarray) -> dict[str, Any]:
    """An OpenAI chat ``image_url`` content part holding the picture as a PNG data URL."""
    b64 = base64.b64encode(png_bytes(picture)).decode("ascii")
    return {"type": "image_url", "image_url": {"url": f"data:image/png;base64,{b64}"}}


def digest_images(messages: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """``messages`` with every image data URL replaced by ``sha256:<hex>`` of its text
    (what transcripts keep: small, and still tells a changed image)."""
    out = []
    for m in messages:
        content = m.get("content")
        if isinstance(content, list):
            parts = []
            for p in content:
                url = (p.get("image_url") or {}).get("url") if isinstance(p, dict) else None
                if isinstance(url, str) and url.startswith("data:"):
                    h = hashlib.sha256(url.encode("ascii")).hexdigest()
                    p = {**p, "image_url": {**p["image_url"], "url": f"sha256:{h}"}}
                parts.append(p)
            m = {**m, "content": parts}
        out.append(m)
    return out


def message_text(message: dict[str, Any]) -> str:
    """The text of a chat message (its text parts joined, for multi-part content)."""
    content = message.get("content")
    if isinstance(content, str):
        return content
    if isinstance(content, list):
        return "\n".join(
            p.get("text", "") for p in content if isinstance(p, dict) and p.get("type") == "text"
        )
    return ""
