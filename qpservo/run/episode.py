"""The episode loop: first stereo frame -> selection -> relations -> servo ticks -> release.

Everything runs behind qpservo's ``Robot`` / ``StereoCamera`` / ``Clock`` protocols.
Ground truth, when the world has it (the simulator does; a real cell does not), is read
only through the optional :class:`Scoring` protocol, and only to *score* the run, never
to control it.

Per tick: capture -> measure the tracked points (tracker) -> kinematic point ``p(q)`` ->
phase machine (goal) -> ``StereoServo.tick`` (estimate, nominal law, QP) -> command.
While the peg's tracked point is hidden inside the hole (insertion), its image position
is dead-reckoned from the estimated cameras and the robot's kinematics, anchored at
the last measurement.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from qpservo.control.servo import StereoServo
from qpservo.errors import QPServoError
from qpservo.interfaces import Clock, Robot, StereoCamera
from qpservo.model.camera import SIDES, project, relative_error
from qpservo.phases.machine import PhaseMachine, equality_target
from qpservo.run.report import ReportWriter, percentiles_ms

_PEG = np.array([0, 1, 4, 5])


@runtime_checkable
class Scoring(Protocol):
    """Optional ground-truth access of a simulated world (scoring only)."""

    def truth(self) -> Any: ...  # .peg_px/.hole_px {side: (2,)}, .lateral_offset_m, ...
    def true_projection(self, side: str) -> np.ndarray: ...
    def mark_insertion_started(self) -> None: ...
    def success(self) -> Any: ...  # .success, .depth_m, .collision_before_insertion, .as_dict()


class EpisodeAbort(QPServoError, RuntimeError):
    """The loop cannot go on (tracking lost, infeasible with on_infeasible='stop', ...)."""


@dataclass
class TickLog:
    """Per-tick series kept for the report and the plots."""

    t: list[float] = field(default_factory=list)
    phase: list[str] = field(default_factory=list)
    err: dict[str, list[float]] = field(default_factory=lambda: {s: [] for s in SIDES})
    true_err: dict[str, list[float]] = field(default_factory=lambda: {s: [] for s in SIDES})
    tick_s: list[float] = field(default_factory=list)
    qp_s: list[float] = field(default_factory=list)
    render_s: list[float] = field(default_factory=list)
    perception_s: list[float] = field(default_factory=list)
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


class Episode:
    """One peg-in-hole episode.

    ``tracker_factory(task, selection, images) -> tracker`` with
    ``tracker.update(images) -> {side: (2,) or None}`` (None: lost this frame).
    ``progress``: called with a one-line status at most every ``progress_every_s``.
    ``frame_hook(t, images, y_peg, y_hole)``: e.g. collects video frames.
    """

    def __init__(
        self,
        task: Any,
        robot: Robot,
        camera: StereoCamera,
        clock: Clock,
        *,
        servo: StereoServo,
        selector: Any,
        tracker_factory: Callable[[Any, Any, Mapping[str, np.ndarray]], Any],
        scoring: Scoring | None = None,
        report: ReportWriter | None = None,
        seed: int = 0,
        max_time_s: float = 90.0,
        release_wait_s: float = 0.5,
        max_lost_frames: int = 10,
        occlusion_guard_px: float = 8.0,
        progress: Callable[[str], None] | None = None,
        progress_every_s: float = 0.5,
        frame_hook: Callable[..., None] | None = None,
    ) -> None:
        self.task = task
        self.robot, self.camera, self.clock = robot, camera, clock
        self.servo = servo
        self.selector = selector
        self.tracker_factory = tracker_factory
        self.scoring = scoring
        self.report = report or ReportWriter(None)
        self.seed = seed
        self.max_time_s = max_time_s
        self.release_wait_s = release_wait_s
        self.max_lost_frames = max_lost_frames
        self.occlusion_guard_px = occlusion_guard_px
        self.progress = progress
        self.progress_every_s = progress_every_s
        self.frame_hook = frame_hook
        self.log = TickLog()
        self.selection: Any = None
        self.machine: PhaseMachine | None = None
        self.phases: list[dict] = []
        self.first_images: dict[str, np.ndarray] | None = None
        self.last_images: dict[str, np.ndarray] | None = None
        self.y_hole: dict[str, np.ndarray] = {}
        self.last_y_peg: dict[str, np.ndarray] = {}
        self.compiled: dict[str, Any] = {}
        self._lost = {s: 0 for s in SIDES}  # consecutive frames without a peg measurement
        self._anchor: dict[str, np.ndarray] | None = None  # dead-reckoning offsets
        self._t_wall0 = time.perf_counter()
        self._ins_cross_mm: float | None = None
        self._ins_start_mm: float | None = None
        # (t, tracked error, true error) per view over alignment's last dwell window
        self._steady: list[tuple[float, dict[str, float], dict[str, float]]] = []
        self._max_violation: dict[str, float] = {}
        self._held: dict[str, np.ndarray] = {}
        self._initial_violation: dict[str, float] = {}

    # ------------------------------------------------------------------ set-up
    def _capture(self) -> dict[str, np.ndarray]:
        t0 = time.perf_counter()
        left, right = self.camera.capture()
        self.log.render_s.append(time.perf_counter() - t0)
        return {"left": left, "right": right}

    def _select(self, images: Mapping[str, np.ndarray]) -> None:
        sel = self.selector.select(self.task, images, seed=self.seed)
        self.selection = sel
        rel = dict(sel.relations)
        # a literal relation wins over the selector's (Task.phase_relation_text); the
        # selector's relations arrive compiled already
        self.compiled = {
            ph.name: sel.compiled[ph.name]
            if ph.relation is None and ph.name in sel.compiled
            else self.task.compile_phase(ph.name, rel)
            for ph in self.task.phases
        }
        self.machine = PhaseMachine.from_task(
            self.task, self.compiled, settings=self.servo.settings
        )
        self.y_hole = {s: sel.point("hole", s) for s in SIDES}
        self.report.update(
            selector={
                **sel.to_dict(),
                "relations_used": {
                    ph.name: self.task.phase_relation_text(ph.name, rel) for ph in self.task.phases
                },
            }
        )

    # ------------------------------------------------------------------ per tick
    def _measure(
        self, tracker: Any, images: Mapping[str, np.ndarray], p: np.ndarray, kind: str
    ) -> dict[str, np.ndarray]:
        """Tracked peg points; dead-reckoned while the point is inside the hole."""
        Ms = self.servo.models_in_use()
        if kind in ("insertion", "release") and self._anchor is None:
            # the peg's bottom disappears into the opening once it is this close to the
            # hole point in the image: from then on, dead-reckon it
            gap = min(self.y_hole[s][1] - self.last_y_peg[s][1] for s in SIDES)
            if gap < self.occlusion_guard_px or kind == "release":
                self._anchor = {s: self.last_y_peg[s] - project(Ms[s], p) for s in SIDES}
        if self._anchor is not None:
            return {s: project(Ms[s], p) + self._anchor[s] for s in SIDES}
        t0 = time.perf_counter()
        meas = tracker.update(images)
        self.log.perception_s.append(time.perf_counter() - t0)
        out = {}
        for s in SIDES:
            y = meas.get(s)
            if y is None:
                self._lost[s] += 1
                if self._lost[s] > self.max_lost_frames:
                    raise EpisodeAbort(
                        f"tracking of the peg point lost in the {s} view for {self._lost[s]} frames"
                    )
                y = self.last_y_peg[s]  # hold the last measurement for a few frames
            else:
                self._lost[s] = 0
            out[s] = np.asarray(y, float)[:2]
        return out

    def _score_tick(self, goal: Any, spec: Any) -> None:
        if self.scoring is None:
            for s in SIDES:
                self.log.true_err[s].append(math.nan)
            self.log.violation_px.append(math.nan)
            return
        tr = self.scoring.truth()
        y_star_true = equality_target(spec, tr.peg_px, tr.hole_px)
        for k, s in enumerate(SIDES):
            if y_star_true is not None:
                ref = y_star_true[2 * k : 2 * k + 2]
            else:  # no equalities: distance to this tick's target, shifted by the hole error
                ref = goal.y_star[s] + (tr.hole_px[s] - self.y_hole[s])
            self.log.true_err[s].append(float(np.linalg.norm(tr.peg_px[s] - ref)))
        v = self._violation(spec, s8_of(tr.peg_px, tr.hole_px))
        self.log.violation_px.append(v)
        if spec.kind in ("approach", "alignment"):
            self._max_violation[spec.kind] = max(self._max_violation.get(spec.kind, 0.0), v)
        if spec.kind == "insertion":
            if self._ins_start_mm is None:
                self._ins_start_mm = 1e3 * tr.lateral_offset_m
            if self._ins_cross_mm is None and tr.insertion_depth_m >= 0.0:
                self._ins_cross_mm = 1e3 * tr.lateral_offset_m

    def _violation(self, spec: Any, s8: np.ndarray) -> float:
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

    def _phase_log(self, t: float) -> None:
        assert self.machine is not None
        name = self.machine.phase.name
        if not self.phases or self.phases[-1]["name"] != name:
            if self.phases:
                self.phases[-1]["end_s"] = t
                self.phases[-1]["reason"] = self._last_event()
            self.phases.append(
                {
                    "name": name,
                    "kind": self.machine.phase.kind,
                    "start_s": t,
                    "end_s": None,
                    "reason": None,
                }
            )
            if self.machine.phase.kind == "insertion" and self.scoring is not None:
                self.scoring.mark_insertion_started()

    def _last_event(self) -> str | None:
        assert self.machine is not None
        if self.machine.failed:
            return self.machine.failed
        done = self.machine.completions
        return done[-1][2] if done else None

    def run(self) -> dict:
        """Run to the end (or an error); returns the report dict. The report file is
        flushed at phase changes and at the end, also on a crash or Ctrl-C."""
        self.report.update(seed=self.seed)
        try:
            self._run()
        except KeyboardInterrupt:
            self._finish("interrupted", "interrupted by the user (Ctrl-C)")
            raise
        except EpisodeAbort as exc:
            return self._finish("failed", str(exc))
        except Exception as exc:
            self._finish("crashed", f"{type(exc).__name__}: {exc}")
            raise
        return self._finish("ok", "episode complete")

    def _run(self) -> None:
        robot, clock = self.robot, self.clock
        robot.set_gripper(True)
        if self.scoring is not None:
            est = self.servo.estimates()
            self.report.update(
                estimate_error_initial={
                    s: relative_error(est[s], self.scoring.true_projection(s)) for s in SIDES
                }
            )
        images = self._capture()
        self.first_images = self.last_images = images
        self._select(images)
        assert self.machine is not None
        self.report.flush()
        tracker = self.tracker_factory(self.task, self.selection, images)
        self.last_y_peg = {s: self.selection.point("peg", s) for s in SIDES}
        dt = clock.control_period_s
        t = clock.now()
        t_progress = -1e9
        released_at = None
        while True:
            if t > self.max_time_s:
                raise EpisodeAbort(
                    f"episode time limit {self.max_time_s:g} s reached "
                    f"in phase {self.machine.phase.name!r}"
                )
            t_tick0 = time.perf_counter()
            q = robot.joint_positions()
            p = self.servo.model.point(q)
            kind = self.machine.phase.kind
            if released_at is None:
                y_peg = self._measure(tracker, images, p, kind)
                self.last_y_peg = y_peg
            goal = self.machine.step(t, p, self.last_y_peg, self.y_hole, self.servo.models_in_use())
            self._phase_log(t)
            if self.machine.failed:
                raise EpisodeAbort(self.machine.failed)
            spec = self.machine.phase
            if spec.kind == "release":
                if released_at is None:
                    robot.command_joint_velocity(np.zeros(robot.dof))
                    robot.set_gripper(False)
                    released_at = t
                    self.report.flush()
                if t - released_at >= self.release_wait_s:
                    break
                t = self._tick()
                continue
            qd, rec = self.servo.tick(q, self.last_y_peg, self.y_hole, goal, dt)
            if rec.status != "optimal" and self.servo.settings.on_infeasible == "stop":
                robot.command_joint_velocity(np.zeros(robot.dof))
                raise EpisodeAbort(
                    f"QP {rec.status} at t={t:.2f}s in phase {spec.name!r}; violated rows: "
                    f"{', '.join(rec.violated) or '-'}"
                )
            robot.command_joint_velocity(qd)
            # logging (controller compute = perception + tick; render excluded)
            self.log.t.append(t)
            self.log.phase.append(spec.name)
            for s in SIDES:
                self.log.err[s].append(rec.error_px[s])
            self.log.tick_s.append(rec.tick_time_s)  # estimation + law + QP build + solve
            self.log.loop_s.append(time.perf_counter() - t_tick0)  # + perception, phases
            self.log.qp_s.append(rec.solve_time_s)
            self.log.status.append(rec.status)
            self._score_tick(goal, spec)
            if spec.kind == "alignment":
                self._steady.append(
                    (
                        t,
                        {s: self.log.err[s][-1] for s in SIDES},
                        {s: self.log.true_err[s][-1] for s in SIDES},
                    )
                )
                while self._steady[0][0] < t - spec.dwell_s:  # the last dwell window
                    self._steady.pop(0)
            if self.progress is not None and t - t_progress >= self.progress_every_s:
                t_progress = t
                self.progress(
                    f"t={t:5.2f}s  {spec.name:<10} err L {rec.error_px['left']:7.2f} px"
                    f"  R {rec.error_px['right']:7.2f} px  tick {1e3 * self.log.tick_s[-1]:5.2f} ms"
                    f"  qp {rec.status}"
                )
            t = self._tick()
            images = self._capture()
            self.last_images = images
            if self.frame_hook is not None:
                self.frame_hook(t, images, self.last_y_peg, self.y_hole, goal)

    def _steady_mean(self, k: int) -> dict[str, float] | None:
        """Mean per view of column ``k`` (1: tracked, 2: true error) of the steady window."""
        if not self._steady:
            return None
        cols = [row[1] if k == 1 else row[2] for row in self._steady]
        return {s: float(np.mean([c[s] for c in cols])) for s in SIDES}

    def _tick(self) -> float:
        t0 = time.perf_counter()
        t = self.clock.tick()
        self.log.clock_s.append(time.perf_counter() - t0)
        return t

    # ------------------------------------------------------------------ report
    def _finish(self, status: str, reason: str) -> dict:
        t_end = self.clock.now()
        if self.phases and self.phases[-1]["end_s"] is None:
            self.phases[-1]["end_s"] = t_end
            self.phases[-1]["reason"] = reason
        fields: dict[str, Any] = {
            "phases": self.phases,
            # steady-state error: mean over the final dwell window of the alignment phase
            "sse_px": self._steady_mean(1),
            "true_sse_px": self._steady_mean(2),
            "align_error_mm": self._ins_cross_mm,
            "align_error_hover_mm": self._ins_start_mm,
            "max_constraint_violation_px": max(
                (v for v in self.log.violation_px if not math.isnan(v)), default=None
            ),
            "max_violation_by_phase_px": self._max_violation,
            "initial_violation_px": self._initial_violation,
            "tick_ms": percentiles_ms(self.log.tick_s),
            "loop_ms": percentiles_ms(self.log.loop_s),
            "qp_ms": percentiles_ms(self.log.qp_s),
            "render_ms": percentiles_ms(self.log.render_s)["median"],
            "perception_ms": percentiles_ms(self.log.perception_s),
            "time_split_s": {
                "render": float(np.sum(self.log.render_s)),
                "perception": float(np.sum(self.log.perception_s)),
                "controller": float(np.sum(self.log.loop_s) - np.sum(self.log.perception_s)),
                "physics": float(np.sum(self.log.clock_s)),
            },
            "ticks": len(self.log.t),
            "infeasible_ticks": sum(s != "optimal" for s in self.log.status),
            "sim_time_s": t_end,
            "wall_time_s": time.perf_counter() - self._t_wall0,
        }
        if self.scoring is not None:
            est = self.servo.estimates()
            fields["estimate_error"] = {
                s: relative_error(est[s], self.scoring.true_projection(s)) for s in SIDES
            }
            try:
                sr = self.scoring.success() if status == "ok" else None
            except Exception as exc:  # scoring must not hide the run's own outcome
                sr = None
                fields["scoring_error"] = f"{type(exc).__name__}: {exc}"
            if sr is not None:
                fields.update(
                    success=bool(sr.success),
                    insertion_depth_mm=1e3 * sr.depth_m,
                    collisions_before_insertion=int(bool(sr.collision_before_insertion)),
                    success_detail=sr.as_dict(),
                )
            else:
                tr = self.scoring.truth()
                fields.update(success=False, insertion_depth_mm=1e3 * tr.insertion_depth_m)
        self.report.update(**fields)
        return self.report.finish(status, reason)
