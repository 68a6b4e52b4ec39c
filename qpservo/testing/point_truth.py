"""Tracked semantic points against the world's ground truth, tick by tick, in an episode.

``run_recorded(task, options, light=...)`` runs one episode (``qpservo.run.runner``) with the
world's lights scaled by ``light`` and returns the report and a :class:`PointLog`: per
control tick the phase, the tracked peg point and the hole point the loop used, and the true
projections of both 3D points, per view. Scoring only (ground truth); the loop never sees it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

VIEWS = ("left", "right")


@dataclass
class PointLog:
    """Per tick: ``phase`` (name), ``peg``/``hole`` {view: (T, 2)} tracked and used points,
    ``true_peg``/``true_hole`` {view: (T, 2)} true projections [px] (lists while
    recording; :meth:`arrays` stacks them)."""

    phase: list[str] = field(default_factory=list)
    peg: dict = field(default_factory=lambda: {v: [] for v in VIEWS})
    hole: dict = field(default_factory=lambda: {v: [] for v in VIEWS})
    true_peg: dict = field(default_factory=lambda: {v: [] for v in VIEWS})
    true_hole: dict = field(default_factory=lambda: {v: [] for v in VIEWS})

    def arrays(self, key: str) -> dict[str, np.ndarray]:
        return {v: np.asarray(getattr(self, key)[v], float).reshape(-1, 2) for v in VIEWS}

    def window(self, phase: str, seconds: float, period_s: float) -> np.ndarray:
        """Indices (K,) of the last ``seconds`` of ``phase`` (a contiguous run of ticks)."""
        idx = np.nonzero(np.array(self.phase) == phase)[0]
        k = max(1, int(round(seconds / period_s)))
        return idx[-k:]


class _TruthTap:
    """The world, with every ``truth()`` the loop asks for kept (the last one pairs with the
    tick's points in ``on_frame``) and its lights scaled by ``light``."""

    def __init__(self, world: Any, light: float) -> None:
        self._world = world
        world.model.light_diffuse[:] = world.model.light_diffuse * light
        self.last_truth = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self._world, name)

    def truth(self):
        self.last_truth = self._world.truth()
        return self.last_truth


def run_recorded(task: Any, options: Any, *, light: float = 1.0) -> tuple[dict, PointLog]:
    """Run one episode (``run_episode(task, options=options)``) with the lights scaled by
    ``light``; returns (the report, the PointLog of the ticks before release)."""
    from qpservo.run.runner import run_episode

    log = PointLog()
    tap: dict[str, _TruthTap] = {}

    def wrap(world: Any) -> _TruthTap:
        tap["w"] = _TruthTap(world, light)
        return tap["w"]

    def on_frame(t, images, y_peg, y_hole, goal) -> None:
        tr = tap["w"].last_truth
        if tr is None:
            return
        log.phase.append(goal.name)
        for v in VIEWS:
            log.peg[v].append(np.asarray(y_peg[v], float)[:2])
            log.hole[v].append(np.asarray(y_hole[v], float)[:2])
            log.true_peg[v].append(np.asarray(tr.peg_px[v], float))
            log.true_hole[v].append(np.asarray(tr.hole_px[v], float))
        tap["w"].last_truth = None

    report = run_episode(task, out_dir=None, options=options, wrap=wrap, on_frame=on_frame)
    return report, log
