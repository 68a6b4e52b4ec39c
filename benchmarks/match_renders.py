"""``match_bench.py --renders DIR``: the matcher on rendered frames with ground truth (the
MuJoCo refuelling-port renders of ``benchmarks/port_renders.py``), per lighting regime and
per source the match starts from.

Sources, as the port chain (``qpservo.perception.port_chain``) runs them:

* ``threshold`` / ``unet``: the template is ``ShapeModel.from_mask`` of that segmenter's mask
  on the taught view; each frame it is matched (cold search, ``polarity="any"``) to that
  segmenter's mask of the frame (``perception.match.on: mask``, the chain's default);
* ``image``: the template cut from the taught image within the threshold mask
  (``ShapeModel.from_image``), matched to the frame's camera image (``match.on: image``);
* ``unet@thr``: the template from the threshold mask of the taught view (nominal light,
  where that mask is good), matched to the U-Net's mask of each frame;
* with ``teach="polygon"`` (``match_bench.py --teach polygon``) also ``unet@poly`` and
  ``threshold@poly``: a CAD-style template taught from the part's geometry, the taught
  view's projected top-face polygons (``template.region``; ``polygon_template.py``), its
  region the polygons themselves, matched to that segmenter's mask of each frame; and
  ``unet@polymask``: ``ShapeModel.from_mask`` of the same polygons' drawing (its region the
  coverage's iso-line), matched to the U-Net's mask.

Per frame: the position error of the template's reference point (the port centre's true
image, projected from the port's geometry by ``port_renders.py``), the angle error of the
port's x axis, and the moments (centroid, area, second-order central) of the matched
region and of the raw mask (the mask chain's region O: the segmenter's soft coverage)
against the exact moments of the projected top-face polygons (area also signed, and the
orientation of the region's principal axis). A frame is *within 1 px*
when a match is returned and its position error is <= 1 px; *missed* when no match scores
``min_score``; *error* when the matcher raised (it never should).

truth.json: {"template": {"image", "mask", "masks": {source: png}, "ref": [x, y],
"region" (optional, the taught view's polygons, as a frame's)},
"min_score", "scale_range", "frames": [{"image", "regime", "seed", "x", "y", "angle_deg",
"region": {"outer": [[[u, v], ...], ...], "holes": [...]}, "masks": {source: png}}]}
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from qpservo.perception.shape_match import Region, ShapeModel, central_moments
from qpservo.perception.shape_match.region import orient

sys.path.insert(0, str(Path(__file__).resolve().parent))  # loaded by path in the tests
from polygon_template import construction_check, polygon_model  # noqa: E402

MOMENT_KEYS = ("centroid_px", "area_pct", "mu2_pct", "orient_deg")
ANGLE_OFF_DEG = 1.0  # an angle error above this is counted
FRAME_MASK = {  # source -> the frame mask it reads
    "image": "threshold",
    "unet@thr": "unet",
    "unet@poly": "unet",
    "threshold@poly": "threshold",
    "unet@polymask": "unet",
}
TEACH = ("masks", "polygon")


def stats(x) -> dict:
    x = np.asarray(x, float)
    if x.size == 0:
        return {"n": 0}
    return {
        "median": float(np.median(x)),
        "p95": float(np.percentile(x, 95)),
        "max": float(x.max()),
        "n": int(x.size),
    }


def principal_angle_deg(cm: dict) -> float:
    """The principal axis angle [deg] of central moments: 0.5 atan2(2 mu11, mu20 - mu02)."""
    return float(np.degrees(0.5 * np.arctan2(2 * cm[(1, 1)], cm[(2, 0)] - cm[(0, 2)])))


def moment_errors(m: dict, truth: dict) -> dict:
    """Centroid [px], area [%] (abs, and signed: area_signed_pct), second-order central
    moments [% of mu20 + mu02] and the principal axis angle [deg] against the truth's."""
    cm, ct = central_moments(m), central_moments(truth)
    norm = ct[(2, 0)] + ct[(0, 2)]
    c = [m[k] / m[(0, 0)] - truth[k] / truth[(0, 0)] for k in ((1, 0), (0, 1))]
    da = (principal_angle_deg(cm) - principal_angle_deg(ct) + 90.0) % 180.0 - 90.0
    return {
        "centroid_px": float(np.hypot(*c)),
        "area_pct": float(100 * abs(m[(0, 0)] / truth[(0, 0)] - 1)),
        "area_signed_pct": float(100 * (m[(0, 0)] / truth[(0, 0)] - 1)),
        "mu2_pct": float(100 * max(abs(cm[k] - ct[k]) for k in cm) / norm),
        "orient_deg": float(abs(da)),
    }


def weighted_moments(weights: np.ndarray) -> dict | None:
    """Raw moments m_pq (p + q <= 2) of a (H, W) weight image in [0, 1] (None if empty)."""
    mm = cv2.moments(weights.astype(np.float64), binaryImage=False)
    if mm["m00"] <= 0:
        return None
    return {(p, q): mm[f"m{p}{q}"] for p in range(3) for q in range(3) if p + q <= 2}


def _read(folder: Path, name: str, flags=cv2.IMREAD_GRAYSCALE) -> np.ndarray:
    img = cv2.imread(str(folder / name), flags)
    if img is None:
        raise SystemExit(f"--renders: cannot read {folder / name}")
    return img if flags == cv2.IMREAD_GRAYSCALE else cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def models(
    folder: Path, spec: dict, *, anisotropic: bool = True, teach: str = "masks"
) -> dict[str, ShapeModel]:
    """One template per source (see the module docstring); anisotropic: scale_x and
    scale_y apart (False: one scale, a tilt left to the homography); teach "polygon": the
    polygon templates too."""
    if teach not in TEACH:
        raise SystemExit(f"--teach: {teach!r}, expected one of {TEACH}")
    tpl, sr = spec["template"], tuple(spec.get("scale_range", (0.85, 1.15)))
    out = {}
    opts: dict[str, Any] = {"scale_range": sr, "anisotropic": anisotropic}
    for src, name in tpl.get("masks", {}).items():
        out[src] = ShapeModel.from_mask(_read(folder, name), **opts)
    if "unet" in out and "threshold" in out:
        out["unet@thr"] = out["threshold"]
    if "image" in tpl and "threshold" in tpl.get("masks", {}):
        img = _read(folder, tpl["image"], cv2.IMREAD_COLOR)
        out["image"] = ShapeModel.from_image(img, _read(folder, tpl["masks"]["threshold"]), **opts)
    if teach == "polygon":
        out |= polygon_models(folder, tpl, tuple(out), opts)
    return out


def polygon_models(folder: Path, tpl: dict, have: tuple[str, ...], opts: dict) -> dict:
    """The ``@poly`` / ``@polymask`` templates from ``template.region`` (module docstring)."""
    if "region" not in tpl:
        raise SystemExit(
            f"--teach polygon: {folder}/truth.json has no template.region (the taught view's "
            "polygons); add it with benchmarks/port_renders.py --out DIR --template-region-only"
        )
    h, w = _read(folder, tpl.get("mask") or next(iter(tpl["masks"].values()))).shape
    exact = polygon_model(tpl["region"], (w, h), **opts)
    out = {f"{src}@poly": exact for src in ("unet", "threshold") if src in have}
    if "unet" in have:
        out["unet@polymask"] = polygon_model(tpl["region"], (w, h), exact=False, **opts)
    return out


def polygon_check(folder: Path, *, anisotropic: bool = True) -> dict:
    """The polygon templates against the taught view's polygons (``construction_check``):
    {"poly": {...}, "polymask": {...}}, without the contours' count."""
    spec = json.loads((folder / "truth.json").read_text())
    opts: dict[str, Any] = {
        "scale_range": tuple(spec.get("scale_range", (0.85, 1.15))),
        "anisotropic": anisotropic,
    }
    ms = polygon_models(folder, spec["template"], ("unet",), opts)
    region = spec["template"]["region"]
    return {
        k.split("@")[1]: construction_check(m, region) for k, m in ms.items() if k != "threshold"
    }


def match_frame(model, src: str, fr: dict, folder: Path, ref, min_score: float) -> dict:
    """One frame through one source: errors against the truth (module docstring)."""
    region = fr["region"]
    truth = Region(
        tuple(orient(np.asarray(c, float), hole=False) for c in region["outer"]),
        tuple(orient(np.asarray(c, float), hole=True) for c in region["holes"]),
    ).moments(2)
    mask = _read(folder, fr["masks"][FRAME_MASK.get(src, src)])
    raw = weighted_moments(mask / 255.0)
    row: dict = {"raw": None if raw is None else moment_errors(raw, truth)}
    img = _read(folder, fr["image"], cv2.IMREAD_COLOR) if src == "image" else mask
    t0 = time.perf_counter()
    try:
        found = model.find(img, min_score=min_score, polarity="any")
    except Exception as exc:  # the bench counts what the matcher must never do
        row["error"] = f"{type(exc).__name__}: {exc}"
        return row
    row["ms"] = 1e3 * (time.perf_counter() - t0)
    if not found:
        return row
    m = found[0]
    p = m.apply((ref - model.ref)[None])[0]  # the port centre's template point, matched
    row["pos_px"] = float(np.hypot(p[0] - fr["x"], p[1] - fr["y"]))
    row["score"] = float(m.score)
    row["angle_hidden"] = m.angle_deg is None and m.key_score is not None
    if m.key_score is not None:
        row["key_score"] = float(m.key_score)
    if m.angle_deg is not None and fr.get("angle_deg") is not None:
        row["angle_deg"] = float(abs((m.angle_deg - fr["angle_deg"] + 180.0) % 360.0 - 180.0))
    row["matched"] = moment_errors(m.region.moments(2), truth)
    return row


def summary(rows: list[dict]) -> dict:
    """Per regime and source: within 1 px, misses, errors, pose errors, moments."""
    pos = np.array([r.get("pos_px", np.inf) for r in rows])
    ang = [r["angle_deg"] for r in rows if "angle_deg" in r]
    out: dict = {
        "frames": len(rows),
        "within_1px_pct": float(100 * np.mean(pos <= 1.0)),
        "missed": sum("pos_px" not in r and "error" not in r for r in rows),
        "errors": sum("error" in r for r in rows),
        "pos_px": stats(pos[np.isfinite(pos)]),
        "angle_deg": stats(ang),
        "angle_off": int(sum(a > ANGLE_OFF_DEG for a in ang)),
        "angle_hidden": int(sum(r.get("angle_hidden", False) for r in rows)),
        "key_score": stats([r["key_score"] for r in rows if "key_score" in r]),
        "ms": stats([r["ms"] for r in rows if "ms" in r]),
        "raw_empty": sum(r["raw"] is None for r in rows),
        "error_messages": sorted({r["error"] for r in rows if "error" in r})[:3],
    }
    for k in MOMENT_KEYS:  # raw over its frames; "better": frames both have, matched closer
        both = [r for r in rows if r.get("matched") and r["raw"]]
        out[k] = {
            "matched": stats([r["matched"][k] for r in rows if r.get("matched")]),
            "raw": stats([r["raw"][k] for r in rows if r["raw"]]),
            "matched_closer_pct": float(
                100 * np.mean([r["matched"][k] < r["raw"][k] for r in both]) if both else np.nan
            ),
        }
    out["area_signed_pct"] = {  # signed: the median tells an offset from a spread
        "matched": stats([r["matched"]["area_signed_pct"] for r in rows if r.get("matched")]),
        "raw": stats([r["raw"]["area_signed_pct"] for r in rows if r["raw"]]),
    }
    return out


def renders(
    folder: Path,
    *,
    sources: tuple[str, ...] | None = None,
    min_score: float | None = None,
    anisotropic: bool | None = None,
    teach: str = "masks",
) -> dict:
    """{regime: {source: summary}} over the folder's frames (module docstring); min_score
    and anisotropic: instead of truth.json's (the port chain's settings when it was
    rendered; absent: 0.7 and True); teach: "polygon" adds the polygon templates."""
    spec = json.loads((folder / "truth.json").read_text())
    aniso = bool(spec.get("anisotropic", True) if anisotropic is None else anisotropic)
    ms = models(folder, spec, anisotropic=aniso, teach=teach)
    if sources is not None:
        ms = {k: v for k, v in ms.items() if k in sources}
    ref = np.asarray(spec["template"]["ref"], float)
    min_score = float(spec.get("min_score", 0.7) if min_score is None else min_score)
    per: dict[tuple[str, str], list] = {}
    for fr in spec["frames"]:
        for src, model in ms.items():
            row = match_frame(model, src, fr, folder, ref, min_score)
            row["seed"] = fr.get("seed")
            per.setdefault((fr.get("regime", "all"), src), []).append(row)
    out: dict = {}
    for (regime, src), rows in per.items():
        out.setdefault(regime, {})[src] = summary(rows) | {"rows": rows}
    return out


def report(res: dict) -> None:
    """The regime x source table."""

    def f(s: dict, d: int = 2) -> str:
        return "-" if not s.get("n") else f"{s['median']:.{d}f}/{s['p95']:.{d}f}/{s['max']:.{d}f}"

    print(
        f"{'regime':12s} {'source':14s} {'n':>3s} {'<=1px':>6s} {'miss':>4s} {'err':>3s} "
        f"{'pos px med/p95/max':>18s} {'angle deg':>18s} {'>1deg':>5s} {'hid':>3s} "
        f"{'centroid px: matched | raw (closer %)':>38s} {'area %: matched | raw':>26s} "
        f"{'signed area %':>15s} {'mu2 %: matched | raw':>26s} {'orient deg':>26s}"
    )
    for regime, by in res.items():
        for src, s in by.items():
            med = {
                k: [s[k][w].get("median", np.nan) for w in ("matched", "raw")]
                for k in (*MOMENT_KEYS, "area_signed_pct")
            }
            mom = [
                f"{med[k][0]:.3f} | {med[k][1]:.3f} ({s[k]['matched_closer_pct']:.0f}%)"
                for k in MOMENT_KEYS
            ]
            sgn = "{:+.3f} | {:+.3f}".format(*med["area_signed_pct"])
            print(
                f"{regime:12s} {src:14s} {s['frames']:3d} {s['within_1px_pct']:6.1f} "
                f"{s['missed']:4d} {s['errors']:3d} {f(s['pos_px']):>18s} "
                f"{f(s['angle_deg']):>18s} {s['angle_off']:5d} {s['angle_hidden']:3d} "
                f"{mom[0]:>38s} {mom[1]:>26s} {sgn:>15s} {mom[2]:>26s} {mom[3]:>26s}"
            )
            for msg in s["error_messages"]:
                print(f"{'':12s}   raised: {msg}")


def report_polygon(chk: dict) -> None:
    """The polygon templates' construction against the taught view's polygons."""
    print("\npolygon templates vs the taught view's top-face polygons (shoelace, edges):")
    for name, c in chk.items():
        print(
            f"  @{name:9s} area {c['area_pct']:+.4f} % of {c['polygon_area_px2']:.1f} px^2, "
            f"centroid {c['centroid_px']:.4f} px, boundary to polygon edges median / max "
            f"{c['boundary_px_median']:.3f} / {c['boundary_px_max']:.3f} px, edge points "
            f"{c['edge_px_median']:.3f} / {c['edge_px_max']:.3f} px, own-boundary pairing "
            f"{c['paired_px']:.3f} px, contours {c['contours'][0]} for {c['contours'][1]} polygons"
        )
