"""What a ``--viewer rerun:FILE.rrd`` recording holds: its size, its entities and their row
counts, and a picture drawn from the recording's own data (both views at one instant with
the logged points and region, and the logged error curves) -- read back with rerun's
``RrdReader``, not a screenshot of the Rerun viewer.

    python benchmarks/viewer_recording.py runs/x/run.rrd --png docs/img/viewer_recording.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np


def _values(column) -> list:
    import pyarrow as pa

    if pa.types.is_duration(column.type):
        return column.cast(pa.int64()).to_pylist()
    return column.to_pylist()


def read(path: str) -> dict[str, list[dict]]:
    """entity path -> rows (time [ns] and component values), static chunks skipped."""
    from rerun.chunk import RrdReader

    rows: dict[str, list[dict]] = {}
    for chunk in RrdReader(path).stream():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if n not in ("log_time", "rerun.controls.RowId")]
        cols = {n: _values(batch.column(n)) for n in names}
        rows.setdefault(chunk.entity_path, []).extend(
            {n: cols[n][i] for n in names} for i in range(batch.num_rows)
        )
    for r in rows.values():
        r.sort(key=lambda x: x.get("time") or 0)
    return rows


def _latest(rows: list[dict], t: int) -> dict | None:
    before = [r for r in rows if (r.get("time") or 0) <= t]
    return before[-1] if before else None


def picture(rows: dict[str, list[dict]], png: str, *, at_fraction: float = 0.25) -> float:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frames = rows["/left/image"]
    frame = frames[int(at_fraction * (len(frames) - 1))]
    t = frame["time"]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4), gridspec_kw={"width_ratios": [1, 1, 1.2]})
    for ax, side in zip(axes[:2], ("left", "right"), strict=True):
        img_row = _latest(rows[f"/{side}/image"], t) or frame
        blob = np.asarray(img_row["EncodedImage:blob"][0], np.uint8)
        bgr = cv2.imdecode(blob, cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(f"{side}/image at t={t} ns is not a decodable image")
        ax.imshow(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        region = _latest(rows.get(f"/{side}/image/region", []), t)
        if region and region.get("LineStrips2D:strips"):
            strip = np.asarray(region["LineStrips2D:strips"][0])
            ax.plot(strip[:, 0], strip[:, 1], color="gold", lw=1.5, label="relation region")
        for key, colour in (("peg", "lime"), ("hole", "red"), ("target", "deepskyblue")):
            r = _latest(rows[f"/{side}/image/{key}"], t)
            if r:
                u, v = r["Points2D:positions"][0]
                ax.plot(u, v, "o", color=colour, ms=6, mec="k", label=key)
        ax.set_title(f"{side}/image at t = {t * 1e-9:.2f} s")
        ax.axis("off")
    axes[0].legend(loc="lower left", fontsize=7)
    for side in ("left", "right"):
        er = rows[f"/error/{side}"]
        axes[2].plot([r["time"] * 1e-9 for r in er], [r["Scalars:scalars"][0] for r in er],
                     label=f"error/{side}")  # fmt: skip
    for r in rows.get("/phase", []):
        axes[2].axvline(r["time"] * 1e-9, color="grey", lw=0.6, ls="--")
        axes[2].text(r["time"] * 1e-9, 1, r["TextLog:text"][0].split()[1], fontsize=7, rotation=90)
    axes[2].axvline(t * 1e-9, color="k", lw=1)
    axes[2].set_yscale("log")
    axes[2].set_xlabel("time [s]")
    axes[2].set_ylabel("|y - y*| [px]")
    axes[2].legend(fontsize=8)
    fig.suptitle("drawn from the .rrd recording's data (rerun.chunk.RrdReader)")
    fig.tight_layout()
    Path(png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=90)
    return t * 1e-9


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rrd")
    ap.add_argument("--png", default=None, help="write the picture here")
    ap.add_argument("--json", default=None, help="write the figures here")
    ap.add_argument("--at", type=float, default=0.1, help="instant, as a fraction of the run")
    args = ap.parse_args()
    rows = read(args.rrd)
    entities = {k: len(v) for k, v in sorted(rows.items())}
    figures = {"file_MB": Path(args.rrd).stat().st_size / 1e6, "entities": entities}
    print(f"{args.rrd}: {figures['file_MB']:.2f} MB")
    for k, n in entities.items():
        print(f"  {k:<24} {n:5d} rows")
    if args.png:
        t = picture(rows, args.png, at_fraction=args.at)
        print(f"picture at t = {t:.2f} s -> {args.png}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2), encoding="utf-8")


if __name__ == "__main__":
    main()
