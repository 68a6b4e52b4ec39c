"""A live view of an episode through Rerun: ``qpservo run ... --viewer rerun[:FILE.rrd]``.

The loop knows nothing of it: the runner's frame hook hands each new stereo frame to
:meth:`RerunViewer.on_frame`, which logs, on the ``time`` timeline (the episode clock [s]):

* ``{left,right}/image`` -- the camera image (JPEG, every ``image_every``-th frame);
* ``{side}/image/peg``, ``/hole``, ``/target`` -- the tracked peg point, the hole point and
  the phase's target ``y*`` [px]; ``{side}/image/region`` -- the outline of the peg region
  the phase's relation rows allow (the hole point fixed), clipped to the image;
* ``error/{side}`` -- the feature error ``|y - y*|`` [px] (the report's error curve);
* ``robot/q/j0..j5`` -- the measured joint positions [rad]; ``world/peg_point`` -- the
  tracked point ``p(q)`` in the base frame [m];
* ``phase`` -- a text entry whenever the phase changes.

``rerun`` is imported only when a viewer is opened (``pip install 'qpservo[viewer]'``);
without it the run stops before the robot moves, with the extra named. Each viewer has
its own ``RecordingStream`` (no global recording).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from qpservo.errors import QPServoError
from qpservo.model.camera import SIDES
from qpservo.run.plots import feasible_polygon
from relations.names import VIEWS, view_columns

_COLOURS = {"peg": (40, 220, 60), "hole": (230, 40, 40), "target": (60, 140, 255)}


class ViewerUnavailable(QPServoError, RuntimeError):
    """The viewer asked for cannot be opened (its package is missing)."""


@dataclass(frozen=True)
class ViewerSpec:
    """``rerun`` (a live viewer is spawned) or ``rerun:FILE.rrd`` (recorded to a file)."""

    kind: str
    path: str | None = None

    @classmethod
    def parse(cls, text: str) -> ViewerSpec:
        kind, _, path = text.partition(":")
        if kind != "rerun":
            raise ValueError(f"--viewer: expects rerun or rerun:FILE.rrd, got {text!r}")
        if path and not path.endswith(".rrd"):
            raise ValueError(f"--viewer rerun:FILE: the file should end in .rrd, got {path!r}")
        return cls(kind, path or None)


def require_rerun() -> Any:
    try:
        import rerun
    except ImportError:
        raise ViewerUnavailable(
            "--viewer rerun needs the rerun-sdk package: pip install 'qpservo[viewer]'"
        ) from None
    return rerun


class RerunViewer:
    """One episode's recording (live or to ``spec.path``); see the module docstring."""

    def __init__(self, spec: ViewerSpec, *, name: str = "qpservo", image_every: int = 3) -> None:
        rr = self.rr = require_rerun()
        self.rec = rr.RecordingStream("qpservo", make_default=False)
        self.rec.send_recording_name(name)
        if spec.path is not None:
            Path(spec.path).parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(spec.path)
        else:
            self.rec.spawn()
        self.image_every = max(1, int(image_every))
        self.frames = 0
        self._phase: str | None = None
        for s in SIDES:
            self.rec.log(f"error/{s}", rr.SeriesLines(names=f"{s} error [px]"), static=True)

    def on_frame(self, ep: Any, t: float, images: Any, y_peg: Any, y_hole: Any, goal: Any) -> None:
        """Log one frame of the episode ``ep`` at episode time ``t`` [s]."""
        rr, rec = self.rr, self.rec
        rec.set_time("time", duration=float(t))
        if self.frames % self.image_every == 0:
            for s in SIDES:
                rec.log(f"{s}/image", rr.Image(images[s]).compress(jpeg_quality=80))
        self.frames += 1
        size = tuple(ep.camera.image_size)
        views = _row_views(goal.A)
        for s in SIDES:
            for key, uv in (("peg", y_peg[s]), ("hole", y_hole[s]), ("target", goal.y_star[s])):
                pt = np.asarray(uv, float)[:2]
                rec.log(f"{s}/image/{key}", rr.Points2D([pt], radii=4, colors=[_COLOURS[key]]))
            poly = feasible_polygon(goal.A, goal.b, views, s, np.asarray(y_hole[s])[:2], size)
            if len(poly) >= 3:
                strip = np.vstack([poly, poly[:1]])
                rec.log(f"{s}/image/region", rr.LineStrips2D([strip], colors=[(255, 220, 0)]))
            else:
                rec.log(f"{s}/image/region", rr.Clear(recursive=False))
            err = float(np.linalg.norm(np.asarray(y_peg[s])[:2] - np.asarray(goal.y_star[s])[:2]))
            rec.log(f"error/{s}", rr.Scalars(err))
        q = np.asarray(ep.robot.joint_positions(), float)
        for j, qj in enumerate(q):
            rec.log(f"robot/q/j{j}", rr.Scalars(float(qj)))
        rec.log("world/peg_point", rr.Points3D([ep.servo.model.point(q)], radii=0.005))
        phase = ep.machine.phase.name if ep.machine is not None else None
        if phase != self._phase:
            self._phase = phase
            rec.log("phase", rr.TextLog(f"phase {phase} at t={t:.2f} s"))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()


def open_viewer(text: str | None, *, name: str = "qpservo") -> RerunViewer | None:
    """The viewer of ``--viewer TEXT`` (None without one)."""
    if not text:
        return None
    return RerunViewer(ViewerSpec.parse(text), name=name)


def _row_views(A: np.ndarray) -> list[str]:
    """Per relation row, the view it constrains ("mixed" when it uses both)."""
    out = []
    for row in A:
        used = [v for v in VIEWS if np.any(row[view_columns(v)] != 0)]
        out.append(used[0] if len(used) == 1 else "mixed")
    return out
