"""Phase logic: turn a task's phases + compiled relations into per-tick goals.

* A phase's DSL **equalities** (``u_peg = u_hole``) define its target ``y*`` per view (the
  hole points are measured; peg coordinates left free by the equalities keep their
  current value).
* A phase with only **inequalities** targets the point of its own region nearest to the
  next phase's target, ``target_margin_px`` inside every row (a 4-variable QP).
* With ``consistent_targets`` the two views' targets are replaced by the reprojection of
  their triangulation with the current estimates, so that they belong to one 3-D point
  (the stereo pair cannot reach an inconsistent pair).
* A phase ends when the median over the last ``dwell_s`` of ``max_c ||dy_c||`` is below
  ``tolerance_px`` (and its inequalities hold on most of those ticks) for half a dwell,
  so a flickering measurement neither ends a phase early nor keeps a converged one from
  ending; ``timeout_s`` fails the machine. A phase with a ``settling`` rule
  (:mod:`qpservo.phases.settling`; alignment by default) then also waits until the error's
  rate is below the rule's bound, or ends after its settle timeout, saying so.
* **insertion** descends along ``insertion_axis`` at ``insertion_speed_m_s`` while the
  ``u`` alignment is servoed and the phase's inequality rows (the alignment rows) are kept
  by the QP; below the rim (the peg point's image at the hole point's ``v`` in both views)
  the ``u`` servo stops with ``insertion_below_rim: axis`` (the default): both views' ``u``
  stay constant only along a line 1-3 deg off the hole's axis, which would drag the peg
  into the wall. It ends after ``insertion_depth_m`` of descent (kinematic point) or when
  the descent stalls. Below the rim, and from ``insertion_yaw_hold_px`` above the hole
  point on, the goal also holds the yaw (``Goal.hold_yaw``): the peg's bottom edges, from
  which the yaw is measured, are seen against the opening, then go out of sight. Above the rim the
  servo turns the descent's feed-forward onto the line where both ``u`` stay put
  (``qpservo.control.feedforward``), so the ``u`` servo has no ramp to lag behind; with
  ``insertion_u_freeze_px`` the ``u`` servo stops that many px above the hole point (both
  views) and the descent goes on along that line (``Goal.neutral``).
* **release** has no motion; it ends at once (the caller opens the gripper).

Example::

    machine = PhaseMachine.from_task(task, compiled_by_phase, settings=task.controller)
    goal = machine.step(t, p, y_peg, y_hole, servo.estimates())
    qd, rec = servo.tick(q, y_peg, y_hole, goal, dt)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qpservo.control.goal import Goal
from qpservo.model.camera import SIDES
from qpservo.phases.settling import ALIGNMENT_SETTLING_RATE_PX_S, Settling, settled_reason
from qpservo.phases.spec import PhaseSpec
from qpservo.phases.targets import (
    equality_target,
    region_target,
    state_vector,
    stereo_consistent,
)
from qpservo.settings.controller import ControllerSettings


@dataclass
class PhaseStatus:
    index: int
    name: str
    kind: str
    started_s: float
    in_tol_since_s: float | None = None
    window: list[tuple[float, float, bool]] = field(default_factory=list)  # (t, err, inside)
    done: bool = False
    failed: str | None = None  # reason, e.g. "timeout"
    events: list[str] = field(default_factory=list)


def settling_of(phase: Any) -> Settling | None:
    """The settling rule of a task's phase (``qpservo.task.spec.Phase``): its
    ``settle_rate_px_s`` (``None``: 0.3 px/s for an alignment phase, none for the other kinds;
    0 switches it off), ``settle_window_s`` and ``settle_timeout_s``."""
    rate = getattr(phase, "settle_rate_px_s", None)
    if rate is None:
        rate = ALIGNMENT_SETTLING_RATE_PX_S if phase.kind == "alignment" else 0.0
    if rate <= 0.0:
        return None
    return Settling(
        rate_px_s=float(rate),
        window_s=float(getattr(phase, "settle_window_s", 0.6)),
        timeout_s=float(getattr(phase, "settle_timeout_s", 3.0)),
    )


class PhaseMachine:
    """Runs phases in order; :meth:`step` returns this tick's :class:`Goal`."""

    def __init__(
        self, phases: Sequence[PhaseSpec], settings: ControllerSettings | None = None
    ) -> None:
        if not phases:
            raise ValueError("a phase machine needs at least one phase")
        self.phases = list(phases)
        self.settings = settings or ControllerSettings()
        self.index = 0
        self.status = PhaseStatus(0, phases[0].name, phases[0].kind, started_s=0.0)
        self._started = False
        self._p_start: np.ndarray | None = None
        self._p_rim: np.ndarray | None = None
        self._p_hist: list[tuple[float, np.ndarray]] = []
        self._frozen = False  # insertion: u no longer servoed above the rim
        self._yaw_hold = False  # insertion: the yaw held from here on
        self.history: list[str] = []
        #: (phase name, time [s], why) of every completed phase, in order
        self.completions: list[tuple[str, float, str]] = []

    @classmethod
    def from_task(
        cls, task: Any, compiled: Mapping[str, Any | None], *, settings=None
    ) -> PhaseMachine:
        """From a ``qpservo.task.spec.Task`` and ``{phase name: relations.Compiled or None}``."""
        specs = [
            PhaseSpec.from_compiled(
                ph.name,
                ph.kind,
                compiled.get(ph.name),
                tolerance_px=ph.tolerance_px,
                dwell_s=ph.dwell_s,
                timeout_s=ph.timeout_s,
                settling=settling_of(ph),
            )
            for ph in task.phases
        ]
        return cls(specs, settings or task.controller)

    @property
    def phase(self) -> PhaseSpec:
        return self.phases[self.index]

    @property
    def finished(self) -> bool:
        return self.index >= len(self.phases) - 1 and self.status.done

    @property
    def failed(self) -> str | None:
        return self.status.failed

    # ------------------------------------------------------------------ targets
    def target(self, index: int, y_peg, y_hole, estimates=None) -> np.ndarray:
        """Peg target (4,) of phase ``index`` for the current measurements."""
        spec = self.phases[index]
        t = equality_target(spec, y_peg, y_hole)
        if t is None:
            on_hole = np.concatenate([np.asarray(y_hole[s], float)[:2] for s in SIDES])
            if spec.A.shape[0] == 0:
                return on_hole  # no relation at all: the peg goes onto the hole point
            nxt = (
                self.target(index + 1, y_peg, y_hole, estimates)
                if index + 1 < len(self.phases) and spec.kind not in ("insertion", "release")
                else on_hole
            )
            t = region_target(spec, nxt, y_hole, margin_px=self.settings.target_margin_px)
        if self.settings.consistent_targets and estimates is not None:
            try:
                t = stereo_consistent(t, estimates)
            except ValueError:
                pass  # triangulated behind a camera: keep the raw target
        return t

    # ------------------------------------------------------------------ per tick
    def step(self, t: float, p: np.ndarray, y_peg, y_hole, estimates=None) -> Goal:
        """Check the current phase's completion with these measurements, advance if done,
        and return the goal for this tick. ``t`` [s], ``p`` (3,) kinematic point [m]."""
        st = self.status
        if not self._started:
            self._started = True
            self._enter(0, t, p)
        spec = self.phase
        if spec.kind == "release":
            if not st.done:
                st.done = True
                st.events.append(f"{t:.3f}s release")
            return Goal({k: np.asarray(y_peg[k])[:2] for k in SIDES}, name=spec.name)
        goal = self._goal(spec, p, y_peg, y_hole, estimates)
        if st.done or st.failed:
            return goal
        # completion
        if spec.kind == "insertion":
            reason = self._insertion_done(t, p, y_peg, y_hole)
        else:
            reason = self._servo_done(t, spec, goal, y_peg, y_hole)
        if reason is not None:
            self._complete(t, p, reason)
            return self._goal(self.phase, p, y_peg, y_hole, estimates)
        if t - st.started_s > spec.timeout_s:
            st.failed = f"phase {spec.name!r} timed out after {spec.timeout_s:g} s"
            st.events.append(st.failed)
        return goal

    def _insertion_done(self, t: float, p: np.ndarray, y_peg, y_hole) -> str | None:
        """Why insertion is complete (depth reached, or the descent stalled), else None."""
        st, s = self.status, self.settings
        axis = np.asarray(s.insertion_axis, float)
        axis = axis / np.linalg.norm(axis)
        assert self._p_start is not None
        if self._p_rim is None and all(y_peg[k][1] >= y_hole[k][1] for k in SIDES):
            self._p_rim = np.asarray(p, float).copy()
        ref = self._p_start if s.insertion_reference == "phase_start" else self._p_rim
        descended = float(axis @ (p - ref)) if ref is not None else -np.inf
        self._p_hist.append((t, p.copy()))
        while self._p_hist and self._p_hist[0][0] < t - 1.0:
            self._p_hist.pop(0)
        ok = descended >= s.insertion_depth_m
        descended = float(axis @ (p - self._p_start))
        t0, p0 = self._p_hist[0]
        stalled = (
            t - t0 > 0.9
            and t - st.started_s > 2.0
            and axis @ (p - p0) < 0.1 * s.insertion_speed_m_s * (t - t0)
        )
        if ok:
            return "depth reached"
        return f"descent stalled at {descended * 1e3:.1f} mm" if stalled else None

    def _servo_done(self, t: float, spec: PhaseSpec, goal: Goal, y_peg, y_hole) -> str | None:
        """Why an approach/alignment phase is complete: the median error over the last
        ``dwell_s`` below the tolerance with the relations held, for half a dwell; else None.
        (The median: one flickering measurement neither ends a phase nor keeps a converged
        one from ending.)"""
        st = self.status
        err = max(float(np.linalg.norm(np.asarray(y_peg[k])[:2] - goal.y_star[k])) for k in SIDES)
        inside = goal.A.shape[0] == 0 or bool(
            np.all(goal.b - goal.A @ state_vector(y_peg, y_hole) >= 0)
        )
        st.window.append((t, err, inside))
        keep_s = max(spec.dwell_s, spec.settling.window_s if spec.settling else 0.0)
        while st.window[0][0] < t - keep_s:
            st.window.pop(0)
        dwell = [w for w in st.window if w[0] >= t - spec.dwell_s]
        med = float(np.median([e for _, e, _ in dwell]))
        held = 2 * sum(i for _, _, i in dwell) > len(dwell)
        if not (med < spec.tolerance_px and held):
            st.in_tol_since_s = None
            return None
        if st.in_tol_since_s is None:
            st.in_tol_since_s = t
        if t - st.started_s < spec.dwell_s or t - st.in_tol_since_s < 0.5 * spec.dwell_s:
            return None
        if spec.settling is None:
            return f"median error {med:.2f} px over {spec.dwell_s:g} s"
        samples = [(tw, e) for tw, e, _ in st.window]
        return settled_reason(
            spec.settling, samples, now_s=t, in_tol_since_s=st.in_tol_since_s, median_px=med
        )

    def _goal(self, spec: PhaseSpec, p, y_peg, y_hole, estimates) -> Goal:
        tgt = self.target(self.index, y_peg, y_hole, estimates)
        y_star = {"left": tgt[0:2], "right": tgt[2:4]}
        if spec.kind == "insertion":
            s = self.settings
            axis = np.asarray(s.insertion_axis, float)
            axis = axis / np.linalg.norm(axis)
            below_rim = self._p_rim is not None and s.insertion_below_rim == "axis"
            u = np.array([1.0, 0.0])
            frozen = not below_rim and self._u_frozen(y_peg, y_hole)
            mask = np.array([0.0, 0.0]) if below_rim or frozen else u
            y_star = {k: np.array([y_hole[k][0], y_peg[k][1]]) for k in SIDES}
            return Goal(
                y_star,
                spec.A,
                spec.b,
                mask={k: mask for k in SIDES},
                feedforward_m_s=s.insertion_speed_m_s * axis,
                name=spec.name,
                hold_yaw=self._yaw_held(y_peg, y_hole),
                neutral={k: u for k in SIDES} if frozen else None,
            )
        return Goal(y_star, spec.A, spec.b, name=spec.name)

    def _u_frozen(self, y_peg, y_hole) -> bool:
        """Whether insertion has stopped servoing u above the rim: the peg point came within
        ``insertion_u_freeze_px`` above the hole point in both views (latched)."""
        freeze = self.settings.insertion_u_freeze_px
        if not self._frozen and freeze > 0:
            self._frozen = _within_above(y_peg, y_hole, freeze)
        return self._frozen

    def _yaw_held(self, y_peg, y_hole) -> bool:
        """Whether insertion holds the yaw: below the rim, or once the peg point came within
        ``insertion_yaw_hold_px`` above the hole point in both views (latched): there the
        bottom edges are seen against the opening and the image yaw is biased (up to 1 deg
        on hexagon_tight trial 2)."""
        band = self.settings.insertion_yaw_hold_px
        if not self._yaw_hold and (
            self._p_rim is not None or (band > 0 and _within_above(y_peg, y_hole, band))
        ):
            self._yaw_hold = True
        return self._yaw_hold

    def _enter(self, index: int, t: float, p: np.ndarray) -> None:
        self.index = index
        ph = self.phases[index]
        self.status = PhaseStatus(index, ph.name, ph.kind, started_s=t)
        self.status.events.append(f"{t:.3f}s enter {ph.name}")
        self.history.append(ph.name)
        self._p_start = np.asarray(p, float).copy()
        self._p_rim = None
        self._p_hist = []
        self._frozen = False
        self._yaw_hold = False

    def _complete(self, t: float, p: np.ndarray, why: str) -> None:
        self.status.events.append(f"{t:.3f}s {self.phase.name} done ({why})")
        self.completions.append((self.phase.name, t, why))
        if self.index + 1 < len(self.phases):
            self._enter(self.index + 1, t, p)
        else:
            self.status.done = True


def _within_above(y_peg, y_hole, px: float) -> bool:
    """The peg point less than ``px`` [px] above the hole point in every view (image v)."""
    return all(y_hole[k][1] - y_peg[k][1] < px for k in SIDES)
