"""Scripted "models" for the loopback server: the answers a good model gives, written
in the reply styles real models use (tests and ``run_styles.py`` only).

``StyleModel(style, obs)`` is a ``FakeOpenAI`` script. It reads each prompt as a
model would (the listed candidates of an object prompt, the numbered points of a
relation prompt), chooses like a good model (the listed point nearest to the
object's semantic point in ``obs``; it never sees more than the prompt otherwise),
and writes the answer in ``style``:

paper          the paper's appendix: ``name = {...}`` assignments, strings over lines
reasoning      a DeepSeek-R1 ``<think>`` block (holding code) before the paper answer
reasoning_field the answer with the reasoning in ``reasoning_content`` beside it
fenced_json    a ```json block after some prose
bare_json      prose, then a bare JSON object
python_dict    a bare Python-literal dict (single quotes, tuples)
structured     JSON in the schema of ``response_format`` (asserts it was requested)
vision         picks by number, after checking both views arrived as decodable PNGs
"""

from __future__ import annotations

import base64
import json
import re

import numpy as np
from fake_openai import Scripted

STYLES = (
    "paper",
    "reasoning",
    "reasoning_field",
    "fenced_json",
    "bare_json",
    "python_dict",
    "structured",
    "vision",
)
_CAND = re.compile(r"(?:#(\d+): )?u=([0-9.]+), v=([0-9.]+)")
_LISTED = re.compile(r"#(\d+) \(u=([0-9.]+), v=([0-9.]+)\) (peg|hole)")
SEMANTIC = {"peg": "peg_bottom_center", "hole": "hole_top_center"}
THINK = (
    "<think>\nThe user wants the peg's bottom centre. Let me compute the centroid of the "
    "bottom corners first:\ncentroid = {'u': sum(p[0] for p in pts) / len(pts), 'v': 0}\n"
    "Hmm, that is the point between the two lower corners. relations = {'x': 1} would be "
    "wrong. Let me write the answer.\n</think>\n\n"
)


def text_of(message: dict) -> str:
    c = message["content"]
    return c if isinstance(c, str) else "\n".join(p["text"] for p in c if p["type"] == "text")


def decode_images(message: dict) -> list[np.ndarray]:
    """The PNG images of a message's ``image_url`` parts, decoded (H, W, 3) uint8."""
    import cv2

    out = []
    c = message["content"]
    for p in c if isinstance(c, list) else []:
        if p.get("type") != "image_url":
            continue
        url = p["image_url"]["url"]
        assert url.startswith("data:image/png;base64,"), url[:40]
        data = np.frombuffer(base64.b64decode(url.split(",", 1)[1]), np.uint8)
        img = cv2.imdecode(data, cv2.IMREAD_COLOR)
        assert img is not None and img.ndim == 3, "an image part does not decode as PNG"
        out.append(img)
    return out


class StyleModel:
    def __init__(self, style: str, obs, *, max_px: int | None = None) -> None:
        assert style in STYLES, style
        self.style, self.obs, self.max_px = style, obs, max_px
        self.images_seen: list[tuple[int, int]] = []  # (w, h) of each decoded image

    # -- reading the prompt
    def __call__(self, req: dict, n: int):
        msg = req["messages"][0]
        prompt = text_of(msg)
        if self.style == "structured":
            rf = req.get("response_format") or {}
            assert rf.get("type") == "json_schema", "no structured output was requested"
        if self.style == "vision":
            imgs = decode_images(msg)
            want = 1 if "candidate points (AKAZE)" in prompt else 2
            assert len(imgs) == want, f"{len(imgs)} images arrived, expected {want}"
            for im in imgs:
                h, w = im.shape[:2]
                assert self.max_px is None or max(h, w) <= self.max_px
                self.images_seen.append((w, h))
        if "candidate points (AKAZE)" in prompt:
            return self._object(prompt)
        return self._relation(prompt)

    def _object(self, prompt: str) -> str | Scripted:
        obj = "peg" if "peg candidate points" in prompt else "hole"
        listing = prompt.split("candidate points (AKAZE):", 1)[1]
        cands = [(int(k) if k else None, float(u), float(v)) for k, u, v in _CAND.findall(listing)]
        sem = [p for _, p in self.obs_points(prompt, obj)]
        # like a model: the candidates nearest the object's outline corners first
        order = sorted(cands, key=lambda c: min(np.hypot(c[1] - q[0], c[2] - q[1]) for q in sem))
        feats = {f"f{i}": c for i, c in enumerate(order[:6])}
        core = {f"c{i}": c for i, c in enumerate(order[:4])}
        return self._write(
            {f"{obj}_feature_points": feats, f"{obj}_core_points": core}, numbers=self.numbers
        )

    def obs_points(self, prompt: str, obj: str):
        view = re.search(r"this is the (left|right) camera", prompt).group(1)
        return list(self.obs[view].semantic[obj].items())

    def _relation(self, prompt: str) -> str | Scripted:
        ans: dict = {}
        for view, block in zip(("left", "right"), prompt.split("right view:"), strict=True):
            rows = [(int(k), float(u), float(v), o) for k, u, v, o in _LISTED.findall(block)]
            for obj in ("peg", "hole"):
                q = self.obs[view].semantic[obj][SEMANTIC[obj]]
                mine = [r for r in rows if r[3] == obj]
                best = min(mine, key=lambda r: np.hypot(r[1] - q[0], r[2] - q[1]))
                name = "bottom_center" if obj == "peg" else "top_center"
                ans[f"{obj}_feature_{view}"] = {name: best[:3]}
        ans["relations"] = {
            "approach": "|u_peg - u_hole| < lateral\n    and v_peg < v_hole - delta",
            "alignment": "u_peg = u_hole and v_peg = v_hole - hover",
        }
        return self._write(ans, numbers=self.style != "paper")

    @property
    def numbers(self) -> bool:
        return self.style == "vision"

    # -- writing the answer
    def _write(self, ans: dict, *, numbers: bool) -> str | Scripted:
        def pt(c):
            return c[0] if numbers else (c[1], c[2])

        s = self.style
        if s == "structured":
            out = {}
            for k, d in ans.items():
                if k == "relations":
                    out[k] = {p: " ".join(t.split()) for p, t in d.items()}
                elif "_points" in k:
                    out[k] = [{"name": nm, "u": c[1], "v": c[2]} for nm, c in d.items()]
                else:
                    ((nm, c),) = d.items()
                    out[k] = {"name": nm, "number": c[0]}
            return json.dumps(out)
        if s in ("fenced_json", "bare_json", "vision"):
            out = {
                k: (
                    {p: " ".join(t.split()) for p, t in d.items()}
                    if k == "relations"
                    else {nm: pt(c) if numbers else list(pt(c)) for nm, c in d.items()}
                )
                for k, d in ans.items()
            }
            body = json.dumps(out, indent=2)
            if s == "bare_json":
                return "Here are the points I chose and the relations:\n" + body
            return "Sure. Based on the image and the listed points:\n```json\n" + body + "\n```"
        if s == "python_dict":
            out = {
                k: d if k == "relations" else {nm: pt(c) for nm, c in d.items()}
                for k, d in ans.items()
            }
            return repr(out)
        lines = []
        for k, d in ans.items():
            if k == "relations":
                body = ",\n".join(f'    "{p}": "{t}"' for p, t in d.items())
                lines.append(f"relations = {{\n{body}}}")
            else:
                items = ", ".join(
                    f'"{nm}": ({c[1]:.2f}, {c[2]:.2f})' if not numbers else f'"{nm}": {c[0]}'
                    for nm, c in d.items()
                )
                lines.append(f"{k} = {{{items}}}")
        text = "```\n" + "\n".join(lines) + "\n```"
        if s == "reasoning":
            return THINK + text
        if s == "reasoning_field":
            return Scripted(text=text, reasoning=THINK[7:-10] * 3)
        return text
