"""Pictures of an episode: feature error over time, annotated snapshots, an animation.

matplotlib with the Agg backend only (no display needed).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from relations.names import VIEWS

SIDES = VIEWS
_VIEW_COLS = {"left": slice(0, 4), "right": slice(4, 8)}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def feasible_polygon(
    A: np.ndarray,
    b: np.ndarray,
    views: Sequence[str],
    side: str,
    hole_uv: np.ndarray,
    size: tuple[int, int],
) -> np.ndarray:
    """Region of peg pixel positions allowed by the rows of one view, clipped to the image.

    ``A`` (m, 8), ``b`` (m,) over the relations column order; rows of ``side`` only
    (mixed-view rows are skipped). ``hole_uv`` (2,) fixes the hole columns.
    Returns polygon vertices (k, 2) [px]; empty (0, 2) if the region is empty.
    """
    w, h = size
    poly = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])
    cols = _VIEW_COLS[side]
    for row, bound, view in zip(A, b, views, strict=True):
        if view != side:
            continue
        a = row[cols]
        a_peg, a_hole = a[:2], a[2:]
        if not np.any(a_peg):
            continue
        rhs = bound - a_hole @ hole_uv
        poly = _clip(poly, a_peg, rhs)
        if len(poly) == 0:
            break
    return poly


def _clip(poly: np.ndarray, a: np.ndarray, c: float) -> np.ndarray:
    """Sutherland–Hodgman clip of a convex polygon (k, 2) by the half-plane a·p <= c."""
    out = []
    n = len(poly)
    for i in range(n):
        p, q = poly[i], poly[(i + 1) % n]
        fp, fq = a @ p - c, a @ q - c
        if fp <= 0:
            out.append(p)
        if fp * fq < 0:
            t = fp / (fp - fq)
            out.append(p + t * (q - p))
    return np.array(out) if out else np.zeros((0, 2))


def plot_error(
    path: str | Path,
    t: np.ndarray,
    err_px: dict[str, np.ndarray],
    phases: Sequence[dict],
    *,
    true_err_px: dict[str, np.ndarray] | None = None,
    title: str = "",
) -> None:
    """Feature error norm per view over time with phase boundaries (the paper's Fig. 4).

    ``t`` (n,) [s]; ``err_px[side]`` (n,) [px]; ``phases``: dicts with name/start_s/end_s.
    Series of unequal length (a run stopped between one tick's log appends, e.g. by a
    signal) are plotted over their common first samples.
    """
    series = [*err_px.values(), *((true_err_px or {}).values())]
    n = min([len(t), *(len(v) for v in series)])
    t = np.asarray(t)[:n]
    err_px = {k: np.asarray(v)[:n] for k, v in err_px.items()}
    if true_err_px is not None:
        true_err_px = {k: np.asarray(v)[:n] for k, v in true_err_px.items()}
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4), dpi=110)
    colors = {"left": "tab:blue", "right": "tab:orange"}
    for side in SIDES:
        tracked = np.maximum(err_px[side], 1e-3)
        ax.semilogy(t, tracked, color=colors[side], label=f"{side} (tracked)")
        if true_err_px is not None:
            ax.semilogy(
                t,
                np.maximum(true_err_px[side], 1e-3),
                color=colors[side],
                ls=":",
                label=f"{side} (ground truth)",
            )
    for ph in phases:
        if ph.get("start_s") is None:
            continue
        ax.axvline(ph["start_s"], color="0.6", lw=0.8)
        ax.text(
            ph["start_s"],
            1.02,
            ph["name"],
            transform=ax.get_xaxis_transform(),
            fontsize=8,
            rotation=0,
            va="bottom",
        )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("‖y − y*‖ [px]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    if title:
        ax.set_title(title, pad=18)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_snapshots(
    path: str | Path,
    frames: Sequence[tuple[str, dict[str, np.ndarray]]],
    points: Sequence[dict[str, dict[str, np.ndarray]]],
    regions: Sequence[dict[str, np.ndarray]] | None = None,
) -> None:
    """A grid: one row per (label, {side: image}) frame, columns left/right.

    ``points[i][side]`` maps names ('peg', 'hole', 'target') to (2,) pixels;
    ``regions[i][side]`` is a polygon (k, 2) drawn translucent (the allowed peg region).
    """
    plt = _pyplot()
    n = len(frames)
    fig, axes = plt.subplots(n, 2, figsize=(10, 3.9 * n), dpi=100, squeeze=False)
    style = {"peg": ("lime", "o"), "hole": ("red", "x"), "target": ("yellow", "+")}
    for i, (label, imgs) in enumerate(frames):
        for j, side in enumerate(SIDES):
            ax = axes[i][j]
            ax.imshow(imgs[side])
            if regions is not None and side in regions[i] and len(regions[i][side]) >= 3:
                poly = regions[i][side]
                ax.fill(poly[:, 0], poly[:, 1], color="cyan", alpha=0.15)
                ax.plot(np.r_[poly[:, 0], poly[0, 0]], np.r_[poly[:, 1], poly[0, 1]], "c-", lw=0.8)
            for name, uv in points[i].get(side, {}).items():
                c, m = style.get(name, ("white", "."))
                ax.plot(uv[0], uv[1], marker=m, color=c, ms=8, mew=2, ls="none", label=name)
            ax.set_title(f"{label} — {side}", fontsize=9)
            ax.set_axis_off()
            if i == 0 and j == 0:
                ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_animation(path: str | Path, frames: Sequence[np.ndarray], *, fps: float = 10.0) -> None:
    """Write (H, W, 3) uint8 frames as a GIF (or MP4 when ``path`` ends in .mp4)."""
    import imageio.v2 as imageio

    if not frames:
        return
    if str(path).endswith(".gif"):
        imageio.mimsave(path, list(frames), duration=1.0 / fps, loop=0)
    else:
        imageio.mimsave(path, list(frames), fps=fps)


def plot_feature_errors(
    path: str | Path,
    t: np.ndarray,
    errors: dict[str, np.ndarray],
    *,
    units: dict[str, str] | None = None,
    title: str = "",
) -> None:
    """Each feature's error over time, one panel per feature (the second paper's Fig. 9).

    ``t`` (n,) [s]; ``errors[name]`` (n,) in the feature's units (``units[name]``)."""
    plt = _pyplot()
    names = list(errors)
    fig, axes = plt.subplots(len(names), 1, figsize=(7, 1.6 * len(names) + 0.6), dpi=110)
    axes = np.atleast_1d(axes)
    for ax, name in zip(axes, names, strict=True):
        ax.plot(t, errors[name], lw=1.2)
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.set_ylabel(f"{name}{f' [{units[name]}]' if units and name in units else ''}", fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    if title:
        axes[0].set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_region_snapshots(
    path: str | Path, frames: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray]]
) -> None:
    """One panel per (label, image (H, W, 3), current region mask, desired region mask):
    the current region O (yellow) over the desired one (cyan outline), as Figs. 7-8."""
    import cv2

    plt = _pyplot()
    fig, axes = plt.subplots(1, len(frames), figsize=(4.6 * len(frames), 3.8), dpi=100)
    for ax, (label, img, cur, des) in zip(np.atleast_1d(axes), frames, strict=True):
        out = np.asarray(img, float).copy()
        out[cur] = 0.45 * out[cur] + 0.55 * np.array([255.0, 220.0, 0.0])
        out = np.ascontiguousarray(out.astype(np.uint8))
        cs, _ = cv2.findContours(des.astype(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(out, cs, -1, (0, 255, 255), 1, cv2.LINE_AA)
        ax.imshow(out)
        ax.set_title(label, fontsize=9)
        ax.set_axis_off()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
