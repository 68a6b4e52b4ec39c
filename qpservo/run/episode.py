"""The episode loop: first stereo frame -> selection -> relations -> servo ticks -> release.

Everything runs behind qpservo's ``Robot`` / ``StereoCamera`` / ``Clock`` protocols.
Ground truth, when the world has it (the simulator does; a real cell does not), is read
only through the optional :class:`~qpservo.interfaces.Scoring` protocol, and only to
*score* the run, never to control it.

Per tick: capture -> the peg point (:class:`~qpservo.run.measurement.PegMeasurement`:
tracked, or dead-reckoned inside the hole) -> kinematic point ``p(q)`` -> phase machine
(goal) -> ``StereoServo.tick`` (estimate, nominal law, QP) -> command. The metrics
observer (:class:`~qpservo.run.metrics.EpisodeMetrics`) logs each tick and scores it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpservo.control import StereoServo
from qpservo.interfaces import Clock, Robot, Scoring, StereoCamera
from qpservo.model.camera import SIDES, BehindCamera, project, relative_error
from qpservo.phases.machine import PhaseMachine
from qpservo.phases.spec import PhaseSpec
from qpservo.run.hole import CameraMotion, HoleMonitor, PegStepDetector
from qpservo.run.identification import IdentificationPhase
from qpservo.run.infeasibility import InfeasibilityMonitor
from qpservo.run.measurement import EpisodeAbort, PegMeasurement
from qpservo.run.metrics import EpisodeMetrics, row_violations_px, s8_of, truth_scores
from qpservo.run.report import ReportWriter
from qpservo.run.safety import (
    ContactGuard,
    SafetySettings,
    Terminated,
    Watchdog,
    stop_and_wait,
    stop_robot,
)

#: the identification motion's ticks, as the metrics and the infeasibility monitor see them
IDENTIFICATION = PhaseSpec("identification", "identification")

__all__ = ["Episode", "EpisodeAbort", "LoopLimits", "row_violations_px", "s8_of"]


@dataclass(frozen=True)
class LoopLimits:
    """When the loop gives up or moves on."""

    max_time_s: float = 90.0  # episode time limit [s]
    release_wait_s: float = 0.5  # wait after opening the gripper [s]
    max_lost_frames: int = 45  # consecutive frames a view may be lost (the arm waits stopped)
    max_stale_frames: int = 3  # consecutive repeated frames before a view counts as lost
    occlusion_guard_px: float = 8.0  # dead-reckon the peg this close above the hole [px]
    progress_every_s: float = 0.5  # at most one progress line per this much sim time [s]
    camera_moved_px: float = 2.0  # hole point shift that means a camera moved [px]
    on_infeasible: str = "stop"  # persistent infeasible relations: stop | least_violating
    infeasible_persist_s: float = 0.5  # ... after this long without progress [s]


class Episode:
    """One peg-in-hole episode.

    ``tracker_factory(task, selection, images) -> tracker`` with
    ``tracker.update(images) -> {side: (2,) or None}`` (None: lost this frame).
    ``progress``: called with a one-line status at most every ``limits.progress_every_s``.
    ``frame_hook(t, images, y_peg, y_hole, goal)``: e.g. collects video frames; called after
    every tick, the release phase's included.
    ``phase_hook(name, t)``: called when a phase begins (e.g. to time injected faults).
    ``every_frame``: capture a stereo pair after every tick even when nothing uses it. By
    default a tick whose images no one reads (the peg point dead-reckoned inside the hole,
    no ``frame_hook``) is not rendered; the last frame is captured at the end instead.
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
        limits: LoopLimits = LoopLimits(),
        safety: SafetySettings | None = None,
        progress: Callable[[str], None] | None = None,
        frame_hook: Callable[..., None] | None = None,
        phase_hook: Callable[[str, float], None] | None = None,
        every_frame: bool = False,
    ) -> None:
        self.task = task
        self.robot, self.camera, self.clock = robot, camera, clock
        self.servo = servo
        self.selector = selector
        self.tracker_factory = tracker_factory
        self.scoring = scoring
        self.report = report or ReportWriter(None)
        self.seed = seed
        self.limits = limits
        self.safety = safety = safety or SafetySettings()
        self.watchdog = Watchdog(
            robot,
            timeout_s=safety.watchdog_timeout_s,
            deceleration_rad_s2=safety.stop_deceleration_rad_s2,
            now=clock.now,
        )
        self.guard = ContactGuard(robot, safety)
        self.infeasible = InfeasibilityMonitor(
            policy=limits.on_infeasible,  # type: ignore[arg-type]
            persist_s=limits.infeasible_persist_s,
        )
        self.blind_holds: list[dict] = []  # the arm stopped for lost/stale views
        self._blind: dict | None = None
        self.progress = progress
        self.frame_hook = frame_hook
        self.phase_hook = phase_hook
        self.every_frame = every_frame
        self.frames_skipped = 0  # ticks whose images were not rendered (nothing read them)
        self._frame_stale = False  # last_images is older than the last tick
        self.metrics = EpisodeMetrics()
        self.selection: Any = None
        self.machine: PhaseMachine | None = None
        self.phases: list[dict] = []
        self.first_images: dict[str, np.ndarray] | None = None
        self.last_images: dict[str, np.ndarray] | None = None
        self.y_hole: dict[str, np.ndarray] = {}
        self.compiled: dict[str, Any] = {}
        self.measurement: PegMeasurement | None = None
        self.hole_monitor: HoleMonitor | None = None
        self.step_detector = PegStepDetector()
        self._prev_meas: tuple[dict[str, np.ndarray], np.ndarray] | None = None  # (y, p)
        ident = servo.settings.identification
        self.identification = IdentificationPhase(ident) if ident.duration_s > 0 else None
        self._qd_sent: np.ndarray | None = None  # the command sent at the last tick
        self.reach_relaxed_ticks = 0  # ticks planned past one tick's reach (hard rows conflict)
        self._t_wall0 = time.perf_counter()

    @property
    def log(self):
        """The per-tick series (:class:`~qpservo.run.metrics.TickLog`)."""
        return self.metrics.log

    @property
    def last_y_peg(self) -> dict[str, np.ndarray]:
        """The last peg point per view [px] (the selection's before the first tick)."""
        if self.measurement is not None:
            return self.measurement.last
        return {s: self.selection.point("peg", s) for s in SIDES} if self.selection else {}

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

    def _phase_log(self, t: float) -> None:
        assert self.machine is not None
        name = self.machine.phase.name
        if self.phases and self.phases[-1]["name"] == name:
            return
        if self.phases and self.phases[-1]["end_s"] is None:
            self._end_phase_entry(t, self._last_event())
        kind = self.machine.phase.kind
        self.phases.append(
            {"name": name, "kind": kind, "start_s": t, "end_s": None, "reason": None}
        )
        if kind == "insertion" and self.scoring is not None:
            self.scoring.mark_insertion_started()
        self.report.update(phases=self.phases)
        self.report.flush()  # a killed run still shows the phases it reached
        if self.phase_hook is not None:
            self.phase_hook(name, t)

    def _goal(self, t: float, p: np.ndarray, y_peg: Mapping[str, np.ndarray]) -> tuple:
        """This tick's (goal, phase spec): the identification motion's while it runs, then
        the phase machine's (a failed machine stops the arm and aborts)."""
        assert self.machine is not None
        ident = self._identification_goal(t, y_peg)
        if ident is not None:
            return ident, IDENTIFICATION
        goal = self.machine.step(t, p, y_peg, self.y_hole, self.servo.models_in_use())
        self._phase_log(t)
        if self.machine.failed:
            self._abort(self.machine.failed)
        return goal, self.machine.phase

    def _end_phase_entry(self, t: float, reason: str | None) -> None:
        """Close the last ``phases`` entry; a scored run records the camera estimates'
        relative error at its end."""
        entry = self.phases[-1]
        entry["end_s"], entry["reason"] = t, reason
        if self.scoring is not None:
            est = self.servo.estimates()
            entry["estimate_error"] = {
                s: relative_error(est[s], self.scoring.true_projection(s)) for s in SIDES
            }

    def _identification_goal(self, t: float, y_peg: Mapping[str, np.ndarray]) -> Any:
        """The identification motion's goal while it runs (task setting
        ``controller.identification``), logged as the first ``phases`` entry; else None."""
        ident = self.identification
        if ident is None or ident.done:
            return None
        first = ident.t0 is None
        goal = ident.goal(t, y_peg)
        if first:
            entry = {"name": "identification", "kind": "identification", "start_s": t}
            self.phases.append(entry | {"end_s": None, "reason": None})
            self.report.update(phases=self.phases)
            self.report.flush()
        if goal is None:
            self._end_phase_entry(t, ident.reason)
        return goal

    def _last_event(self) -> str | None:
        assert self.machine is not None
        if self.machine.failed:
            return self.machine.failed
        done = self.machine.completions
        return done[-1][2] if done else None

    # ------------------------------------------------------------------ the loop
    def run(self) -> dict:
        """Run to the end (or an error); returns the report dict. Every exit (success,
        abort, exception, Ctrl-C, :class:`~qpservo.run.safety.Terminated`) first stops the
        arm (deceleration-bounded) and waits for it to rest, then writes the report. The
        report file is flushed after selection, at every phase change and at the end."""
        self.report.update(seed=self.seed)
        try:
            self._run()
        except KeyboardInterrupt:
            self._finish("interrupted", "interrupted by the user (Ctrl-C)")
            raise
        except Terminated as exc:
            self._finish("terminated", str(exc))
            raise
        except EpisodeAbort as exc:
            return self._finish("failed", str(exc))
        except BehindCamera as exc:  # a diverged estimate: a safe stop, not a crash
            return self._finish("failed", f"the camera estimate diverged: {exc}")
        except Exception as exc:
            self._finish("crashed", f"{type(exc).__name__}: {exc}")
            raise
        return self._finish("ok", "episode complete")

    def _start(self) -> dict[str, np.ndarray]:
        """Grasp, first frame, selection, tracker; returns the first images."""
        self.robot.set_gripper(True)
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
        self.report.flush()
        tracker = self.tracker_factory(self.task, self.selection, images)
        self.measurement = PegMeasurement(
            tracker,
            {s: self.selection.point("peg", s) for s in SIDES},
            self.y_hole,
            max_lost_frames=self.limits.max_lost_frames,
            occlusion_guard_px=self.limits.occlusion_guard_px,
            max_stale_frames=self.limits.max_stale_frames,
        )
        self.hole_monitor = HoleMonitor(self.y_hole, moved_px=self.limits.camera_moved_px)
        return images

    def _run(self) -> None:
        images = self._start()
        assert self.machine is not None and self.measurement is not None
        robot, lim = self.robot, self.limits
        t = self.clock.now()
        t_progress = -1e9
        released_at = None
        while True:
            if t > lim.max_time_s:
                raise EpisodeAbort(
                    f"episode time limit {lim.max_time_s:g} s reached "
                    f"in phase {self.machine.phase.name!r}"
                )
            t_tick0 = time.perf_counter()
            contact = self.guard.check(self.machine.phase.kind)
            if contact is not None:
                self._abort(f"{contact} at t={t:.2f}s")
            q = robot.joint_positions()
            # the velocity the robot's speedj reference holds now: the last tick's command
            # (UR's reference ramps from it, not from the measured speed, which contacts
            # disturb), the measured velocity after a stop or a tick without a command
            qd_ref = self._qd_sent if self._qd_sent is not None else robot.joint_velocities()
            self._qd_sent = None
            p = self.servo.model.point(q)
            if released_at is None:
                Ms = self.servo.models_in_use()
                self.measurement.measure(images, p, self.machine.phase.kind, Ms)
            y_peg = self.measurement.last
            self._check_cameras(t, p)
            if released_at is None and self.measurement.blind:
                self._blind_hold(t)  # the arm decelerates to a stop until the views are back
                t = self._tick()
                images = self.last_images = self._capture()
                continue
            self._blind_end(t)
            goal, spec = self._goal(t, p, y_peg)
            if spec.kind == "release":
                self._command(np.zeros(robot.dof))
                if released_at is None:
                    robot.set_gripper(False)
                    released_at = t
                    self.report.flush()
                if t - released_at >= lim.release_wait_s:
                    break
                t = self._tick()
                if self.frame_hook is not None:
                    images = self._next_frame(t, y_peg, goal)
                else:  # (a wrapped world keeps its frame stream: no capture at the end)
                    self._frame_stale = not self.every_frame
                continue
            qd, rec = self.servo.tick(
                q,
                y_peg,
                self.y_hole,
                goal,
                self.clock.control_period_s,
                learn=self.measurement.fresh,
                qd_now=qd_ref,
            )
            if rec.status != "optimal" and self.servo.settings.on_infeasible == "stop":
                self._abort(
                    f"QP {rec.status} at t={t:.2f}s in phase {spec.name!r}; violated rows: "
                    f"{', '.join(rec.violated) or '-'}"
                )
            self.reach_relaxed_ticks += rec.reach_relaxed
            stop = self.infeasible.on_tick(t, spec.name, rec)
            if stop is not None:
                self._abort(stop)
            self._command(qd)
            self.metrics.on_tick(t, spec, rec, time.perf_counter() - t_tick0)
            truth = self.scoring.truth() if self.scoring is not None else None
            self.metrics.score(truth, goal, spec, self.y_hole)
            if self.progress is not None and t - t_progress >= lim.progress_every_s:
                t_progress = t
                self.progress(_progress_line(t, spec.name, rec))
            t = self._tick()
            images = self._next_frame(t, y_peg, goal)

    def _next_frame(self, t: float, y_peg: Mapping[str, np.ndarray], goal: Any) -> Any:
        """The images after a tick, for the next measurement and the frame hook; not
        rendered when neither reads them (the previous images are returned, unread)."""
        assert self.measurement is not None and self.last_images is not None
        if self.frame_hook is None and self.measurement.dead_reckoning and not self.every_frame:
            self.frames_skipped += 1
            self._frame_stale = True
            return self.last_images
        images = self.last_images = self._capture()
        self._frame_stale = False
        if self.frame_hook is not None:
            self.frame_hook(t, images, y_peg, self.y_hole, goal)
        return images

    def _command(self, qd: np.ndarray) -> None:
        """A fresh motion command (feeds the watchdog)."""
        self.robot.command_joint_velocity(qd)
        self._qd_sent = np.array(qd, dtype=float)
        self.watchdog.feed()

    def _check_cameras(self, t: float, p: np.ndarray) -> None:
        """Signs of camera motion: the hole re-measured somewhere else, or (the hole hidden)
        a step in one view's peg point the motion does not explain. A camera that moved
        gets the new hole point and a translated, re-opened estimate (:mod:`.hole`)."""
        assert self.measurement is not None and self.hole_monitor is not None
        assert self.machine is not None
        m, phase = self.measurement, self.machine.phase.name
        hole = m.hole_measured
        events = self.hole_monitor.update(t, phase, hole) if hole else []
        if events:
            self.step_detector.reset()
        prev, fresh = self._prev_meas, all(m.fresh.values()) and not m.dead_reckoning
        self._prev_meas = ({s: m.last[s].copy() for s in SIDES}, p.copy()) if fresh else None
        if fresh and prev is not None and not events:
            Ms = self.servo.models_in_use()
            res = {
                s: m.last[s] - (prev[0][s] + project(Ms[s], p) - project(Ms[s], prev[1]))
                for s in SIDES
            }
            for ev in self.step_detector.update(t, phase, res, set(hole)):
                self.hole_monitor.adopt(ev)
                events.append(ev)
        for ev in events:
            self._camera_moved(ev)

    def _camera_moved(self, ev: CameraMotion) -> None:
        assert self.measurement is not None and self.hole_monitor is not None
        shift = np.array(ev.shift_px)
        self.servo.estimators[ev.view].shift_image(shift)
        moved = getattr(self.measurement.tracker, "camera_moved", None)
        if callable(moved):
            moved(ev.view, shift)
        if self.measurement.anchor is not None:  # dead-reckoning: the anchor moves too
            self.measurement.anchor[ev.view] = self.measurement.anchor[ev.view] + shift
        self.report.update(camera_moved=[e.as_dict() for e in self.hole_monitor.events])
        self.report.flush()

    def _blind_hold(self, t: float) -> None:
        """A view is lost (or stale too long): stop once, then hold the stop."""
        assert self.measurement is not None
        if self._blind is None:
            stop_robot(self.robot, self.safety.stop_deceleration_rad_s2)
            self._blind = {"start_s": t, "end_s": None, "views": list(self.measurement.blind)}
            self.blind_holds.append(self._blind)
        self.watchdog.feed()  # the stop is the command in force

    def _blind_end(self, t: float) -> None:
        if self._blind is not None:
            self._blind["end_s"] = t
            self._blind = None

    def _abort(self, reason: str) -> None:
        """Stop the arm, then end the episode as failed with ``reason``."""
        stop_robot(self.robot, self.safety.stop_deceleration_rad_s2)
        raise EpisodeAbort(reason)

    def _tick(self) -> float:
        t0 = time.perf_counter()
        self.watchdog.check()  # never a control period on a stale command
        t = self.clock.tick()
        self.log.clock_s.append(time.perf_counter() - t0)
        return t

    # ------------------------------------------------------------------ report
    def _stop_on_exit(self, reason: str) -> dict[str, Any]:
        """The exit's stop: commanded, then waited for (bounded); its record."""
        try:
            return stop_and_wait(self.robot, self.clock, reason, self.safety).as_dict()
        except Exception as exc:  # a broken robot/clock must not hide the run's outcome
            stop_robot(self.robot, self.safety.stop_deceleration_rad_s2)
            return {"reason": reason, "error": f"{type(exc).__name__}: {exc}"}

    def _finish(self, status: str, reason: str) -> dict:
        if self._frame_stale:  # the pictures' last frame: the scene as the episode ends
            try:
                self.last_images = self._capture()
            except Exception:  # a lost camera must not hide the run's outcome
                pass
        moved = self.hole_monitor.events if self.hole_monitor is not None else []
        if moved and status != "ok":
            reason = f"{reason} ({self.hole_monitor.summary()})"  # type: ignore[union-attr]
        stop = self._stop_on_exit(reason)
        t_end = self.clock.now()
        if self.phases and self.phases[-1]["end_s"] is None:
            self.phases[-1]["end_s"] = t_end
            self.phases[-1]["reason"] = reason
        perception_s = self.measurement.perception_s if self.measurement is not None else []
        fields: dict[str, Any] = {
            "phases": self.phases,
            **self.metrics.fields(perception_s),
            "sim_time_s": t_end,
            "stop": stop,
            "watchdog_trips_s": list(self.watchdog.trips),
            "blind_holds": self.blind_holds,
            "camera_moved": [e.as_dict() for e in moved],
            "lost_frames": self.measurement.lost_frames if self.measurement else 0,
            "stale_frames": self.measurement.gate.stale_frames if self.measurement else 0,
            "reach_relaxed_ticks": self.reach_relaxed_ticks,
            "frames_skipped": self.frames_skipped,
            **self.guard.fields(),
            **self.infeasible.fields(),
            "wall_time_s": time.perf_counter() - self._t_wall0,
        }
        if self.scoring is not None:
            fields.update(truth_scores(self.scoring, self.servo.estimates(), status))
        self.report.update(**fields)
        return self.report.finish(status, reason)


def _progress_line(t: float, phase: str, rec: Any) -> str:
    return (
        f"t={t:5.2f}s  {phase:<10} err L {rec.error_px['left']:7.2f} px"
        f"  R {rec.error_px['right']:7.2f} px  tick {1e3 * rec.tick_time_s:5.2f} ms"
        f"  qp {rec.status}"
    )
