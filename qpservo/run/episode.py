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
from typing import Any

import numpy as np

from qpservo.control import StereoServo
from qpservo.interfaces import Clock, Robot, Scoring, StereoCamera
from qpservo.model.camera import SIDES, BehindCamera
from qpservo.perception.points import SemanticError
from qpservo.perception.segmentation import SegmentationError
from qpservo.phases.machine import PhaseMachine
from qpservo.phases.spec import PhaseSpec
from qpservo.run.capture import FrameStream
from qpservo.run.hole import CameraWatch, adopt_camera_motion
from qpservo.run.identification import IDENTIFICATION, IdentificationPhase
from qpservo.run.infeasibility import InfeasibilityMonitor
from qpservo.run.limits import LoopLimits
from qpservo.run.loop_fields import loop_fields
from qpservo.run.measurement import EpisodeAbort, PegMeasurement
from qpservo.run.metrics import (
    EpisodeMetrics,
    estimate_error,
    row_violations_px,
    s8_of,
    true_projections,
    truth_scores,
)
from qpservo.run.peg_tracker import with_measured_yaw
from qpservo.run.phase_log import PhaseLog
from qpservo.run.report import ReportWriter
from qpservo.run.safety import (
    BlindHold,
    ContactGuard,
    SafetySettings,
    Terminated,
    Watchdog,
    stop_on_exit,
    stop_robot,
)
from qpservo.run.selection import compiled_relations, selector_report
from qpservo.run.summary import progress_line
from qpservo.selectors.base import SelectionError

#: what the loop meets when the views do not show what the task needs (the selection finds
#: no valid point, a mask is empty): the arm is stopped and the episode failed, not crashed
PERCEPTION_ERRORS = (SegmentationError, SemanticError, SelectionError)

__all__ = ["Episode", "EpisodeAbort", "LoopLimits", "row_violations_px", "s8_of"]


class Episode:
    """One peg-in-hole episode.

    ``tracker_factory(task, selection, images) -> tracker`` with
    ``tracker.update(images) -> {side: (2,) or None}`` (None: lost this frame).
    ``progress``: called with a one-line status at most every ``limits.progress_every_s``.
    ``frame_hook(t, images, y_peg, y_hole, goal)``: e.g. collects video frames; called after
    every tick, the release phase's included.
    ``phase_hook(name, t)``: called when a phase begins (e.g. to time injected faults).
    ``every_frame``: render after every tick, even when no one reads it (:mod:`.capture`).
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
        limits: LoopLimits | None = None,
        safety: SafetySettings | None = None,
        progress: Callable[[str], None] | None = None,
        frame_hook: Callable[..., None] | None = None,
        phase_hook: Callable[[str, float], None] | None = None,
        every_frame: bool = False,
    ) -> None:
        self.task, self.servo, self.selector = task, servo, selector
        self.robot, self.camera, self.clock = robot, camera, clock
        self.tracker_factory, self.scoring, self.seed = tracker_factory, scoring, seed
        self.report = report or ReportWriter(None)
        self.limits = limits = limits or LoopLimits()
        self.safety = safety = safety or SafetySettings()
        self.watchdog = Watchdog.of(robot, safety, now=clock.now)
        self.guard = ContactGuard(robot, safety)
        self.infeasible = InfeasibilityMonitor(
            policy=limits.on_infeasible,  # type: ignore[arg-type]
            persist_s=limits.infeasible_persist_s,
        )
        self.blind = BlindHold(
            robot, self.watchdog, deceleration_rad_s2=safety.stop_deceleration_rad_s2
        )
        self.progress, self.frame_hook, self.phase_hook = progress, frame_hook, phase_hook
        self.metrics = EpisodeMetrics()
        self.frames = FrameStream(camera, self.metrics.log.render_s, every_frame=every_frame)
        self.phase_log = PhaseLog(
            self.report, estimate_error=self._estimate_error if scoring is not None else None
        )
        self.selection: Any = None
        self.machine: PhaseMachine | None = None
        self.y_hole: dict[str, np.ndarray] = {}
        self.compiled: dict[str, Any] = {}
        self.measurement: PegMeasurement | None = None
        self.cameras: CameraWatch | None = None
        ident = servo.settings.identification
        self.identification = (
            IdentificationPhase(ident, self.phase_log) if ident.duration_s > 0 else None
        )
        self._qd_sent: np.ndarray | None = None  # the command sent at the last tick
        self.reach_relaxed_ticks = 0  # ticks planned past one tick's reach (hard rows conflict)
        self._t_progress = -1e9  # sim time of the last progress line [s]
        self.wall_start = time.perf_counter()  # the loop's wall-clock start [s]

    @property
    def phases(self) -> list[dict]:
        """The phases reached (:class:`~qpservo.run.phase_log.PhaseLog` entries)."""
        return self.phase_log.entries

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
    @property
    def first_images(self) -> dict[str, np.ndarray] | None:
        return self.frames.first

    @property
    def last_images(self) -> dict[str, np.ndarray] | None:
        return self.frames.last

    def _select(self, images: Mapping[str, np.ndarray]) -> None:
        sel = self.selector.select(self.task, images, seed=self.seed)
        self.selection = sel
        self.compiled = compiled_relations(self.task, sel)
        self.machine = PhaseMachine.from_task(
            self.task, self.compiled, settings=self.servo.settings
        )
        self.y_hole = {s: sel.point("hole", s) for s in SIDES}
        self.report.update(selector=selector_report(self.task, sel))

    def _phase_log(self, t: float) -> None:
        assert self.machine is not None
        if not self.phase_log.follow(self.machine, t):
            return
        name, kind = self.machine.phase.name, self.machine.phase.kind
        if kind == "insertion" and self.scoring is not None:
            self.scoring.mark_insertion_started()
        if self.phase_hook is not None:
            self.phase_hook(name, t)

    def _goal(self, t: float, p: np.ndarray, y_peg: Mapping[str, np.ndarray]) -> tuple:
        """This tick's (goal, phase spec): the identification motion's while it runs, then
        the phase machine's (a failed machine stops the arm and aborts)."""
        assert self.machine is not None
        ident = self.identification  # the motion's goal while it runs (first phase entry)
        ident_goal = ident.goal(t, y_peg) if ident is not None else None
        if ident_goal is not None:
            return ident_goal, IDENTIFICATION
        goal = self.machine.step(t, p, y_peg, self.y_hole, self.servo.models_in_use())
        self._phase_log(t)
        if self.machine.failed:
            self._abort(self.machine.failed)
        spec = self.machine.phase
        yaw_on = self.servo.settings.yaw_servo
        tracker = getattr(self.measurement, "tracker", None)
        return with_measured_yaw(goal, spec.kind, tracker, enabled=yaw_on), spec

    def _estimate_error(self) -> dict[str, float]:
        """The camera estimates' relative error now, per view (needs ground truth)."""
        return estimate_error(self.servo.estimates(), self.scoring)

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
        except PERCEPTION_ERRORS as exc:  # the views do not show what the task needs
            return self._finish("failed", f"perception: {type(exc).__name__}: {exc}")
        except Exception as exc:
            self._finish("crashed", f"{type(exc).__name__}: {exc}")
            raise
        return self._finish("ok", "episode complete")

    def _start(self) -> dict[str, np.ndarray]:
        """Grasp, first frame, selection, tracker; returns the first images."""
        self.robot.set_gripper(True)
        if self.scoring is not None:
            self.report.update(estimate_error_initial=self._estimate_error())
        images = self.frames.capture()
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
        self.cameras = CameraWatch(self.y_hole, moved_px=self.limits.camera_moved_px)
        return images

    def _run(self) -> None:
        images = self._start()
        assert self.machine is not None and self.measurement is not None
        robot, lim = self.robot, self.limits
        t = self.clock.now()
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
                self.blind.hold(t, list(self.measurement.blind))  # decelerate, wait for views
                t = self._tick()
                images = self.frames.capture()
                continue
            self.blind.end(t)
            goal, spec = self._goal(t, p, y_peg)
            if spec.kind == "release":
                released_at = self._release(t, released_at)
                if t - released_at >= lim.release_wait_s:
                    break
                t = self._tick()
                if self.frame_hook is not None:
                    images = self._next_frame(t, y_peg, goal)
                else:
                    self.frames.unread_tick()
                continue
            self._servo_tick(t, q, qd_ref, y_peg, goal, spec, t_tick0)
            t = self._tick()
            images = self._next_frame(t, y_peg, goal)

    def _next_frame(self, t: float, y_peg: Mapping[str, np.ndarray], goal: Any) -> Any:
        """The images after a tick, for the next measurement and the frame hook (not
        rendered when neither reads them: :mod:`.capture`)."""
        m, hook, st = self.measurement, self.frame_hook, self.task.perception
        assert m is not None
        regions = None  # a frame hook (the video) sees whole frames
        if hook is None and st.read_regions:
            regions = m.read_regions(motion_px=st.read_region_motion_px)
        images = self.frames.next(hook is not None or not m.dead_reckoning, regions)
        if hook is not None:
            hook(t, images, y_peg, self.y_hole, goal)
        return images

    def _release(self, t: float, released_at: float | None) -> float:
        """A release tick: the arm held still, the gripper opened at the first; returns
        when it opened [s]."""
        self._command(np.zeros(self.robot.dof))
        if released_at is None:
            self.robot.set_gripper(False)
            self.report.flush()
            return t
        return released_at

    def _servo_tick(
        self,
        t: float,
        q: np.ndarray,
        qd_ref: np.ndarray,
        y_peg: Mapping[str, np.ndarray],
        goal: Any,
        spec: PhaseSpec,
        t_tick0: float,
    ) -> None:
        """One controller tick: the servo's command (an infeasible QP, or relations that
        stay infeasible, stop the arm and abort), sent, logged and scored."""
        assert self.measurement is not None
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
        true_Ms = true_projections(self.scoring) if truth is not None else None
        self.metrics.score(truth, goal, spec, self.y_hole, true_projections=true_Ms)
        if self.progress is not None and t - self._t_progress >= self.limits.progress_every_s:
            self._t_progress = t
            self.progress(progress_line(t, spec.name, rec))

    def _command(self, qd: np.ndarray) -> None:
        """A fresh motion command (feeds the watchdog)."""
        self.robot.command_joint_velocity(qd)
        self._qd_sent = np.array(qd, dtype=float)
        self.watchdog.feed()

    def _check_cameras(self, t: float, p: np.ndarray) -> None:
        """Signs of camera motion (:class:`~qpservo.run.hole.CameraWatch`); a camera that
        moved is adopted (:func:`~qpservo.run.hole.adopt_camera_motion`)."""
        watch, m = self.cameras, self.measurement
        assert m is not None and watch is not None and self.machine is not None
        for ev in watch.update(t, self.machine.phase.name, m, p, self.servo.models_in_use):
            adopt_camera_motion(ev, self.servo, m)
            self.report.update(camera_moved=[e.as_dict() for e in watch.events])
            self.report.flush()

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
    def _finish(self, status: str, reason: str) -> dict:
        self.frames.refresh_at_end()  # the pictures' last frame: the scene at the end
        moved = self.cameras.events if self.cameras is not None else []
        if moved and status != "ok":
            reason = f"{reason} ({self.cameras.summary()})"  # type: ignore[union-attr]
        stop = stop_on_exit(self.robot, self.clock, reason, self.safety)
        t_end = self.clock.now()
        self.phase_log.end(t_end, reason, score=False)
        self.report.update(**loop_fields(self, t_end, stop, moved))
        if self.scoring is not None:
            self.report.update(**truth_scores(self.scoring, self.servo.estimates(), status))
        return self.report.finish(status, reason)
