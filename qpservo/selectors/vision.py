"""What a vision model sees: a view, downscaled, with numbered points drawn on it.

``annotated_view(image, points, max_side_px=...)`` returns the picture (RGB uint8,
longest side at most ``max_side_px``) with each listed point drawn as a dot and its
number, in the object's colour; ``image_part`` wraps a picture as an OpenAI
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


def downscale(image: np.ndarray, max_side_px: int) -> tuple[np.ndarray, float]:
    """(picture, scale): ``image`` (H, W, 3) uint8 shrunk so its longest side is at most
    ``max_side_px`` (never enlarged); scale = new / old size."""
    import cv2

    h, w = image.shape[:2]
    s = min(1.0, float(max_side_px) / max(h, w))
    if s >= 1.0:
        return np.ascontiguousarray(image).copy(), 1.0
    size = (max(1, round(w * s)), max(1, round(h * s)))
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA), s


def annotated_view(
    image: np.ndarray,
    points: Sequence[tuple[int, str, tuple[float, float]]],
    *,
    max_side_px: int = 512,
) -> np.ndarray:
    """The view with ``points`` [(number, object, (u, v) [px, full size])] drawn and
    numbered; (h, w, 3) uint8 with max(h, w) <= max_side_px."""
    import cv2

    pic, s = downscale(image, max_side_px)
    font, scale = cv2.FONT_HERSHEY_SIMPLEX, 0.35
    for number, obj, (u, v) in points:
        x, y = int(round(u * s)), int(round(v * s))
        color = COLORS.get(obj, (255, 255, 255))
        cv2.circle(pic, (x, y), 2, color, -1, cv2.LINE_AA)
        org = (x + 3, y - 3)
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
