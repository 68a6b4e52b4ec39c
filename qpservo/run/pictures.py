"""The pictures of a run: annotated video frames, the error plot and the snapshots."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from qpservo.model.camera import SIDES
from relations.names import VIEWS, view_columns


def annotated_pair(images, y_peg, y_hole, goal) -> np.ndarray:
    import cv2

    out = []
    for s in SIDES:
        img = np.ascontiguousarray(images[s])
        for uv, color in (
            (y_peg[s], (0, 255, 0)),
            (y_hole[s], (255, 0, 0)),
            (goal.y_star[s], (255, 255, 0)),
        ):
            cv2.circle(img, (int(round(uv[0])), int(round(uv[1]))), 4, color, 1, cv2.LINE_AA)
        out.append(cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2)))
    return np.hstack(out)


def write_pictures(out: Path, ep: Any, frames: list[np.ndarray]) -> None:
    from qpservo.run.plots import feasible_polygon, plot_error, plot_snapshots, write_animation

    out.mkdir(parents=True, exist_ok=True)
    t = np.asarray(ep.log.t)
    err = {s: np.asarray(ep.log.err[s]) for s in SIDES}
    true_err = {s: np.asarray(ep.log.true_err[s]) for s in SIDES}
    plot_error(
        out / "error.png",
        t,
        err,
        ep.phases,
        true_err_px=true_err,
        title=f"{ep.task.name}: feature error per view",
    )
    if ep.first_images is not None and ep.last_images is not None and ep.machine is not None:
        size = ep.camera.image_size
        first_spec = ep.machine.phases[0]
        regions = [
            {
                s: feasible_polygon(
                    first_spec.A, first_spec.b, _row_views(first_spec.A), s, ep.y_hole[s], size
                )
                for s in SIDES
            },
            {},
        ]
        pts0 = {s: {"peg": ep.selection.point("peg", s), "hole": ep.y_hole[s]} for s in SIDES}
        pts1 = {s: {"peg": ep.last_y_peg[s], "hole": ep.y_hole[s]} for s in SIDES}
        plot_snapshots(
            out / "snapshots.png",
            [
                (f"first frame ({first_spec.name} region)", ep.first_images),
                ("last frame", ep.last_images),
            ],
            [pts0, pts1],
            regions,
        )
    if frames:
        write_animation(out / "episode.gif", frames, fps=10)


def _row_views(A: np.ndarray) -> list[str]:
    """Per relation row, the view it constrains ("mixed" when it uses both)."""
    views = []
    for row in A:
        used = [v for v in VIEWS if np.any(row[view_columns(v)] != 0)]
        views.append(used[0] if len(used) == 1 else "mixed")
    return views
