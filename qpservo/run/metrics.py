"""What an episode measures about itself: per-tick series and the report's figures.

:class:`EpisodeMetrics` observes the loop (one :meth:`~EpisodeMetrics.on_tick` per control
tick) and, when the world can score (a simulator has ground truth, a real cell does not),
the truth (:meth:`~EpisodeMetrics.score`). It never influences the control: the loop only
hands it what happened. :meth:`~EpisodeMetrics.fields` gives the report's figures.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from qpservo.control import Goal, TickRecord
from qpservo.interfaces import Scoring, Truth
from qpservo.model.camera import SIDES, relative_error
from qpservo.phases.spec import PhaseSpec
from qpservo.phases.targets import equality_target, stereo_consistent
from qpservo.run.report import percentiles_ms
from relations.names import PEG_COLUMNS

_PEG = np.array(PEG_COLUMNS)


@dataclass
class TickLog:
    """Per-tick series kept for the report and the plots."""

    t: list[float] = field(default_factory=list)
    phase: list[str] = field(default_factory=list)
    err: dict[str, list[float]] = field(default_factory=lambda: {s: [] for s in SIDES})
    true_err: dict[str, list[float]] = field(default_factory=lambda: {s: [] for s in SIDES})
    #: the true error against the literal per-view target (no 3-D point need reach it)
    true_err_literal: dict[str, list[float]] = field(default_factory=lambda: {s: [] for s in SIDES})
    tick_s: list[float] = field(default_factory=list)
    qp_s: list[float] = field(default_factory=list)
    render_s: list[float] = field(default_factory=list)
    clock_s: list[float] = field(default_factory=list)  # waiting for the next tick (physics)
    loop_s: list[float] = field(default_factory=list)  # all compute of a tick but rendering
    violation_px: list[float] = field(default_factory=list)
    status: list[str] = field(default_factory=list)


def row_violations_px(A: np.ndarray, b: np.ndarray, s8: np.ndarray) -> np.ndarray:
    """Per-row violation of ``A s <= b`` in pixels of peg motion (rows normalised by the
    norm of their peg coefficients), shape (m,); <= 0 where a row holds."""
    scale = np.linalg.norm(A[:, _PEG], axis=1)
    scale[scale < 1e-12] = 1.0
    return (A @ s8 - b) / scale


def s8_of(y_peg: Mapping[str, np.ndarray], y_hole: Mapping[str, np.ndarray]) -> np.ndarray:
    """The relations' 8-column state ``[u_peg, v_peg, u_hole, v_hole]`` per view."""
    return np.concatenate([np.r_[y_peg[s][:2], y_hole[s][:2]] for s in SIDES])


class EpisodeMetrics:
    """Series and figures of one episode (see the module docstring)."""

    def __init__(self) -> None:
        self.log = TickLog()
        # (t, tracked, true, true literal error) per view over alignment's last dwell window
        self._steady: deque[tuple[float, dict, dict, dict]] = deque()  # see _steady_mean
        self._max_violation: dict[str, float] = {}
        self._held: dict[str, np.ndarray] = {}
        self._initial_violation: dict[str, float] = {}
        self._ins_cross_mm: float | None = None
        self._ins_start_mm: float | None = None

    # ------------------------------------------------------------------ per tick
    def on_tick(self, t: float, spec: PhaseSpec, rec: TickRecord, loop_s: float) -> None:
        """Log one control tick (``loop_s``: its compute time, rendering excluded)."""
        log = self.log
        log.t.append(t)
        log.phase.append(spec.name)
        for s in SIDES:
            log.err[s].append(rec.error_px[s])
        log.tick_s.append(rec.tick_time_s)  # estimation + law + QP build + solve
        log.loop_s.append(loop_s)  # + perception, phases
        log.qp_s.append(rec.solve_time_s)
        log.status.append(rec.status)

    def score(
        self,
        truth: Truth | None,
        goal: Goal,
        spec: PhaseSpec,
        y_hole: Mapping[str, np.ndarray],
        *,
        true_projections: Mapping[str, np.ndarray] | None = None,
    ) -> None:
        """Compare the tick with the ground truth (``None``: the world cannot score).
        ``true_projections`` {side: (3, 4)}: the true cameras, which make the true target
        stereo-consistent (see :meth:`_score_truth`); without them it is the literal one."""
        if truth is None:
            for s in SIDES:
                self.log.true_err[s].append(math.nan)
                self.log.true_err_literal[s].append(math.nan)
            self.log.violation_px.append(math.nan)
        else:
            self._score_truth(truth, goal, spec, y_hole, true_projections)
        if spec.kind == "alignment":
            self._steady_window(self.log.t[-1], spec.dwell_s)

    def _score_truth(
        self,
        tr: Truth,
        goal: Goal,
        spec: PhaseSpec,
        y_hole: Mapping[str, np.ndarray],
        true_projections: Mapping[str, np.ndarray] | None = None,
    ) -> None:
        """The true error per view: the true peg point's projection against the phase's
        target from the true points. The literal target (``v_peg = v_hole - hover`` in each
        view) is generally reached by no 3-D point (``hover`` px is a different height per
        view; 0.1-1.0 px of residual with the true cameras on the paper's trials), so the
        true error is taken against the true cameras' reprojection of the 3-D point that
        best explains it (``targets.stereo_consistent``), the point the loop's
        stereo-consistent target stands for; the literal error is kept beside it."""
        literal = equality_target(spec, tr.peg_px, tr.hole_px)
        consistent = literal
        if literal is not None and true_projections is not None:
            try:
                consistent = stereo_consistent(literal, true_projections)
            except ValueError:
                consistent = literal
        for k, s in enumerate(SIDES):
            if literal is not None and consistent is not None:
                ref, ref_lit = consistent[2 * k : 2 * k + 2], literal[2 * k : 2 * k + 2]
            else:  # no equalities: distance to this tick's target, shifted by the hole error
                ref = ref_lit = goal.y_star[s] + (tr.hole_px[s] - y_hole[s])
            self.log.true_err[s].append(float(np.linalg.norm(tr.peg_px[s] - ref)))
            self.log.true_err_literal[s].append(float(np.linalg.norm(tr.peg_px[s] - ref_lit)))
        v = self._violation(spec, s8_of(tr.peg_px, tr.hole_px))
        self.log.violation_px.append(v)
        if spec.kind in ("approach", "alignment"):
            self._max_violation[spec.kind] = max(self._max_violation.get(spec.kind, 0.0), v)
        if spec.kind == "insertion":
            if self._ins_start_mm is None:
                self._ins_start_mm = 1e3 * tr.lateral_offset_m
            if self._ins_cross_mm is None and tr.insertion_depth_m >= 0.0:
                self._ins_cross_mm = 1e3 * tr.lateral_offset_m

    def _steady_window(self, t: float, dwell_s: float) -> None:
        log = self.log
        self._steady.append(
            (
                t,
                {s: log.err[s][-1] for s in SIDES},
                {s: log.true_err[s][-1] for s in SIDES},
                {s: log.true_err_literal[s][-1] for s in SIDES},
            )
        )
        while self._steady[0][0] < t - dwell_s:  # keep the last dwell window
            self._steady.popleft()

    def _violation(self, spec: PhaseSpec, s8: np.ndarray) -> float:
        """Largest true violation [px] of this phase's rows, counted for each row only once
        it has held (a barrier keeps a region it is in; a start outside it is recorded
        separately as ``initial_violation_px``)."""
        if spec.A.shape[0] == 0:
            return 0.0
        viol = row_violations_px(spec.A, spec.b, s8)
        held = self._held.setdefault(spec.name, np.zeros(len(viol), bool))
        if spec.name not in self._initial_violation:
            self._initial_violation[spec.name] = float(max(0.0, viol.max()))
        held |= viol <= 0.0
        return float(max(0.0, np.max(np.where(held, viol, 0.0))))

    # ------------------------------------------------------------------ report
    def _steady_mean(self, k: int) -> dict[str, float] | None:
        """Mean per view of column ``k`` (1: tracked, 2: true, 3: true literal error) of the
        steady window."""
        if not self._steady:
            return None
        cols = [cast(dict[str, float], row[k]) for row in self._steady]
        return {s: float(np.mean([c[s] for c in cols])) for s in SIDES}

    def _steady_end(self, k: int) -> dict[str, float] | None:
        """Column ``k`` (1: tracked, 2: true error) per view at alignment's last tick."""
        if not self._steady:
            return None
        return dict(cast(dict[str, float], self._steady[-1][k]))

    def fields(self, perception_s: list[float]) -> dict[str, Any]:
        """The report's figures; ``perception_s``: the tracker's time per frame [s]."""
        log = self.log
        return {
            # steady-state error: mean over the final dwell window of the alignment phase,
            # which ends once the error has settled (qpservo.phases.settling)
            "sse_px": self._steady_mean(1),
            "true_sse_px": self._steady_mean(2),
            # the same against the literal per-view target (the figure before issue 12y)
            "true_sse_literal_px": self._steady_mean(3),
            # the error at the alignment phase's end (its last tick)
            "alignment_end_error_px": self._steady_end(1),
            "true_alignment_end_error_px": self._steady_end(2),
            "align_error_mm": self._ins_cross_mm,
            "align_error_hover_mm": self._ins_start_mm,
            "max_constraint_violation_px": max(
                (v for v in log.violation_px if not math.isnan(v)), default=None
            ),
            "max_violation_by_phase_px": self._max_violation,
            "initial_violation_px": self._initial_violation,
            "tick_ms": percentiles_ms(log.tick_s),
            "loop_ms": percentiles_ms(log.loop_s),
            "qp_ms": percentiles_ms(log.qp_s),
            "render_ms": percentiles_ms(log.render_s)["median"],
            "perception_ms": percentiles_ms(perception_s),
            "time_split_s": {
                "render": float(np.sum(log.render_s)),
                "perception": float(np.sum(perception_s)),
                "controller": float(np.sum(log.loop_s) - np.sum(perception_s)),
                "physics": float(np.sum(log.clock_s)),
            },
            "ticks": len(log.t),
            "infeasible_ticks": sum(s != "optimal" for s in log.status),
        }


def true_projections(scoring: Any) -> dict[str, np.ndarray] | None:
    """The true cameras now, per view (scoring only; the loop never reads them), or None
    when the world has no ground truth of them."""
    true_projection = getattr(scoring, "true_projection", None)
    if true_projection is None:
        return None
    return {s: true_projection(s) for s in SIDES}


def estimate_error(estimates: Mapping[str, np.ndarray], scoring: Any) -> dict[str, float]:
    """Each camera estimate's relative error against the true camera, per view (a world
    with ground truth only: ``scoring.true_projection``)."""
    return {s: relative_error(estimates[s], scoring.true_projection(s)) for s in SIDES}


def truth_scores(
    scoring: Scoring, estimates: Mapping[str, np.ndarray], status: str
) -> dict[str, Any]:
    """Ground-truth figures of a finished run (a simulated world only): estimate error,
    success (only for a run that finished, ``status == "ok"``), depth, contacts and forces."""
    out: dict[str, Any] = {"estimate_error": estimate_error(estimates, scoring)}
    try:  # a run that did not finish is scored as it stands (no settling physics)
        sr = scoring.success(settle=status == "ok")
    except Exception as exc:  # scoring must not hide the run's own outcome
        out["scoring_error"] = f"{type(exc).__name__}: {exc}"
        tr = scoring.truth()
        out.update(success=False, insertion_depth_mm=1e3 * tr.insertion_depth_m)
        return out
    out.update(
        success=bool(sr.success) and status == "ok",
        insertion_depth_mm=1e3 * sr.depth_m,
        collisions_before_insertion=int(bool(sr.collision_before_insertion)),
        true_peak_contact_force_N=sr.max_force_N,
        true_peak_contact_force_before_insertion_N=sr.max_force_before_insertion_N,
        max_descent_force_N=sr.max_descent_force_N,
        success_detail=sr.as_dict(),
    )
    return out
