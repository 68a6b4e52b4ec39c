"""The eye-in-hand episode: teach the desired region, then servo the wrist camera onto it.

Everything runs behind qpservo's ``Robot`` / ``RGBDCamera`` / ``Clock`` protocols; the
desired view comes from the world's ``desired_view()`` (on hardware: the frame captured
with the arm jogged to the desired pose; in simulation: rendered there, the paper's
Fig. 8). Ground truth (``truth()``) is read only to score the run.

Per tick: capture RGB-D -> the perception chain (``qpservo.perception.port_chain``:
segment, optionally match the shape template, region O) -> moments, extreme points,
plane from depth -> ``EyeInHandServo.tick`` (features, nominal twist, QP) -> command. A
frame without a region (port not segmented, match rejected) commands zero velocity and
is counted; more than ``perception.max_lost_frames`` in a row end the episode (a safe
stop, with the reason). The loop ends when the feature errors have stayed settled for
``success.dwell_s`` (then the depth and the angle are checked, ``qpservo.run.port_checks``:
a failing check is a safe stop with the reason), at ``success.max_time_s``, or at such a
safe stop. Every exit stops the arm as the stereo loop does (``qpservo.run.safety``:
``stop_on_exit`` commands the stop and waits, bounded, for the joints to rest; its record
is the report's ``stop``), and a watchdog, checked after each frame's perception and
before each clock tick, stops the arm when no command was sent within
``SafetySettings.watchdog_timeout_s`` (a slow camera or perception on a wall clock).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qpservo.control.eye_in_hand import EyeInHandServo, MomentGoal
from qpservo.perception.port_chain import ChainFrame, PortChain
from qpservo.perception.port_segmentation import SegmentationFailed, Segmenter
from qpservo.run.convergence import OVERSHOOT_FLOOR, overshoot
from qpservo.run.port_checks import (
    SAFE_STOPS,
    DepthDisagrees,
    PortLost,
    SpeedExceeded,
    YawUnresolved,
    check_depth,
    depth_disagreement_mm,
    observability,
    plane_distance_m,
    yaw_verdict,
)
from qpservo.run.port_scoring import convergence, perception_record, safety_record
from qpservo.run.report import REPORT_FIELDS, ReportWriter, percentiles_ms
from qpservo.run.safety import SafetySettings, Terminated, Watchdog, stop_on_exit

__all__ = [
    "DepthDisagrees",
    "PortEpisode",
    "PortLost",
    "SpeedExceeded",
    "YawUnresolved",
    "depth_disagreement_mm",
    "plane_distance_m",
    "port_report",
]

# feature errors below these count as settled (x_n, y_n, a_n in metres, angles in rad)
SETTLED = {"x_n": 1e-4, "y_n": 1e-4, "a_n": 3e-4, "alpha": 2e-3, "t_x": 2e-3, "t_y": 2e-3}
UNITS = {"x_n": "m", "y_n": "m", "a_n": "m", "alpha": "rad", "t_x": "1", "t_y": "1"}


@dataclass
class PortLog:
    t: list[float] = field(default_factory=list)
    errors: dict[str, list[float]] = field(default_factory=dict)
    pose: list[dict[str, float]] = field(default_factory=list)  # truth (scoring only)
    alpha_controlled: list[bool] = field(default_factory=list)
    tick_s: list[float] = field(default_factory=list)
    qp_s: list[float] = field(default_factory=list)
    perception_s: list[float] = field(default_factory=list)
    status: list[str] = field(default_factory=list)
    perception: list[str] = field(default_factory=list)  # the chain's status per frame
    score: list[float] = field(default_factory=list)  # the match's score (NaN: none)
    cam_pos: list[np.ndarray] = field(default_factory=list)  # truth camera position [m]
    qd_ratio: list[float] = field(default_factory=list)  # max |qd_i| / qd_max_i measured


def teach(world: Any, chain: PortChain, K: np.ndarray, z_star: float, alpha_tol: float):
    """The goal from the desired view through the chain: its region's moments and the
    plane seen there; returns (goal, rgb, the taught ChainFrame)."""
    rgb, depth = world.desired_view()
    frame = chain.teach(rgb, depth, K)
    obs = frame.observation
    assert obs is not None
    goal = MomentGoal(obs.moments, z_star, alpha_tol=alpha_tol, plane=obs.plane, name="taught")
    return goal, rgb, frame


#: the measured camera speed (the joint speeds through the kinematics) that stops the arm, as
#: a multiple of ``controller.max_speed_m_s``: the QP bounds the command, this the motion
SPEED_GUARD = 1.5


class PortEpisode:
    """One eye-in-hand episode (see module docstring)."""

    def __init__(
        self,
        task: Any,
        robot: Any,
        camera: Any,
        clock: Any,
        *,
        servo: EyeInHandServo,
        segmenter: Segmenter | None = None,
        chain: PortChain | None = None,
        scoring: Any = None,
        report: ReportWriter | None = None,
        frame_hook: Any = None,
        safety: SafetySettings | None = None,
    ) -> None:
        self.task, self.robot, self.camera, self.clock = task, robot, camera, clock
        if (chain is None) == (segmenter is None):
            raise ValueError("PortEpisode: give either a segmenter (mask features) or a chain")
        self.chain = chain or PortChain(segmenter, features="mask")  # type: ignore[arg-type]
        self.servo, self.scoring = servo, scoring
        self.max_lost = int(getattr(getattr(task, "perception", None), "max_lost_frames", 15))
        self.report = report or ReportWriter(None)
        self.frame_hook = frame_hook
        self.log = PortLog()
        self.goal: MomentGoal | None = None
        self.first: tuple[np.ndarray, np.ndarray] | None = None
        self.last: tuple[np.ndarray, np.ndarray] | None = None
        self.desired: tuple[np.ndarray, np.ndarray] | None = None
        self.desired_frame: ChainFrame | None = None
        self.safety = safety or SafetySettings()
        self.watchdog = Watchdog.of(robot, self.safety, now=clock.now)
        self._reads: list = []  # the settled frames' angle reads (the yaw check)

    def run(self) -> dict:
        t_wall = time.perf_counter()
        reason, status = "timeout", "ok"
        try:
            K = self.camera.intrinsics
            c = self.task.controller
            goal, rgb_d, frame_d = teach(
                self.camera, self.chain, K, self.task.desired_distance_m, c.alpha_tol
            )
            self.goal, self.desired_frame = goal, frame_d
            self.desired = (rgb_d, _region(frame_d))
            self.report.update(
                alpha_observable=goal.alpha_observable,
                observability=observability(goal.alpha_observable),
            )
            reason = self._loop(K)
        except (SegmentationFailed, PortLost) as exc:
            reason, status = f"port lost: {exc}", "failed"
        except SAFE_STOPS as exc:
            reason, status = str(exc), "failed"
        except KeyboardInterrupt:
            reason, status = "interrupted", "interrupted"
            raise
        except Terminated as exc:
            reason, status = str(exc), "terminated"
            raise
        except Exception as exc:
            reason, status = f"{type(exc).__name__}: {exc}", "crashed"
            raise
        finally:  # first, always: the stop, waited for (bounded)
            stop = stop_on_exit(self.robot, self.clock, reason, self.safety)
            self.report.update(stop=stop, watchdog_trips_s=list(self.watchdog.trips))
            self._score(time.perf_counter() - t_wall, stopped=status != "ok")
            self.result = self.report.finish(status, reason)
        return self.result

    def _loop(self, K: np.ndarray) -> str:
        s = self.task.success
        dt = self.clock.control_period_s
        settled_since: float | None = None
        goal = self.goal
        assert goal is not None
        lost_run = 0
        qd_last = np.zeros(self.robot.dof)  # the command the robot holds (at rest first)
        while True:
            t0 = time.perf_counter()
            t = self.clock.now()
            rgb, depth = self.camera.capture_rgbd()
            frame = self.chain.observe(rgb, depth, K)
            t1 = time.perf_counter()
            if self.watchdog.check():  # capture + perception outlasted the command: stopped
                qd_last = np.zeros(self.robot.dof)
            if frame.observation is None:  # counted, never learned from: hold still
                qd_last = self._command(np.zeros(self.robot.dof))
                self._record_lost(t, frame, t1 - t0, rgb)
                lost_run += 1
                settled_since = None
                self._reads.clear()
                if lost_run > self.max_lost:
                    raise PortLost(
                        f"safe stop after {lost_run} frames in a row without the port "
                        f"({frame.status}: {frame.reason})"
                    )
                if self._tick() > s.max_time_s:
                    return f"timeout ({s.max_time_s} s)"
                continue
            lost_run = 0
            qd, rec = self.servo.tick(
                self.robot.joint_positions(), frame.observation, goal, dt, qd_now=qd_last
            )
            qd_last = self._command(qd)
            self._record(t, rec, t1 - t0, time.perf_counter() - t0, frame)
            region = _region(frame)
            if self.first is None:
                self.first = (rgb, region)
            self.last = (rgb, region)
            if self.frame_hook is not None:
                self.frame_hook(t, rgb, frame, self.desired[1] if self.desired else None)
            ok = all(abs(v) <= SETTLED[k] for k, v in rec.errors.items())
            settled_since = (settled_since if settled_since is not None else t) if ok else None
            self._reads = [*self._reads, frame.angle] if ok else []
            if settled_since is not None and t - settled_since >= s.dwell_s:
                self._check_depth(frame)
                self._check_yaw()
                return "converged: feature errors settled"
            if rec.status == "failed":
                return f"QP failed: {rec.solver_status}"
            if self._tick() > s.max_time_s:
                return f"timeout ({s.max_time_s} s)"

    def _command(self, qd: np.ndarray) -> np.ndarray:
        """Send a joint velocity command (dof,) [rad/s] (feeds the watchdog); returns it."""
        self.robot.command_joint_velocity(qd)
        self.watchdog.feed()
        return np.asarray(qd, float)

    def _tick(self) -> float:
        """The clock's tick, the watchdog checked first (never a period on a stale command)."""
        self.watchdog.check()
        return float(self.clock.tick())

    def _check_yaw(self) -> None:
        """At convergence, a keyed port whose angle the chain reads on the grey image
        (``perception.angle: grey``): the settled frames' reads must resolve it, else
        ``YawUnresolved`` (``qpservo.run.port_checks.yaw_verdict``)."""
        goal = self.goal
        if goal is None or not goal.alpha_observable or not self.chain.reads_angle:
            return
        why = yaw_verdict(self._reads, bound_deg=float(self.task.success.yaw_deg))
        if why is not None:
            raise YawUnresolved(f"safe stop: the image features settled but {why}")

    def _check_depth(self, frame: ChainFrame) -> None:
        """At convergence: the depth image's distance to the port plane against the
        taught one; raises ``DepthDisagrees`` past ``perception.max_depth_disagreement_mm``
        (the moments settled where the image's edge is not the port's: blur, defocus)."""
        tol = getattr(getattr(self.task, "perception", None), "max_depth_disagreement_mm", None)
        taught = self.desired_frame.observation if self.desired_frame is not None else None
        if tol is None or taught is None or frame.observation is None:
            return
        dz = depth_disagreement_mm(frame.observation, taught)
        self.report.update(depth_disagreement_mm=dz)
        check_depth(dz, tol)

    def _record_lost(self, t: float, frame: ChainFrame, perception_s: float, rgb) -> None:
        L = self.log
        L.t.append(t)
        for v in L.errors.values():
            v.append(np.nan)
        L.alpha_controlled.append(False)
        L.tick_s.append(perception_s)
        L.qp_s.append(0.0)
        L.perception_s.append(perception_s)
        L.status.append("no region")
        L.perception.append(frame.status)
        L.score.append(np.nan if frame.score is None else frame.score)
        self._record_safety()
        if self.frame_hook is not None:
            self.frame_hook(t, rgb, frame, self.desired[1] if self.desired else None)

    def _record(self, t: float, rec, perception_s: float, tick_s: float, frame) -> None:
        L = self.log
        L.perception.append(frame.status)
        L.score.append(np.nan if frame.score is None else frame.score)
        L.t.append(t)
        for k, v in rec.errors.items():
            L.errors.setdefault(k, [np.nan] * (len(L.t) - 1)).append(v)
        for k in L.errors:
            if len(L.errors[k]) < len(L.t):
                L.errors[k].append(np.nan)
        L.alpha_controlled.append(rec.alpha_controlled)
        L.tick_s.append(tick_s)
        L.qp_s.append(rec.solve_time_s)
        L.perception_s.append(perception_s)
        L.status.append(rec.status)
        self._record_safety()

    def _record_safety(self) -> None:
        """Truth pose error, camera position and the measured joint speeds (the safety
        bounds' evidence; truth is read for scoring only)."""
        L = self.log
        if self.scoring is not None:
            tr = self.scoring.truth()
            L.pose.append(tr.error)
            T = getattr(tr, "T_wc", None)
            if T is not None:
                L.cam_pos.append(np.asarray(T, float)[:3, 3].copy())
        speeds = getattr(self.robot, "joint_velocities", None)  # not every Robot says
        if speeds is not None:
            qd = np.asarray(speeds(), float)
            qd_max = np.asarray(getattr(self.servo.camera, "qd_max", np.inf), float)
            L.qd_ratio.append(float(np.max(np.abs(qd) / qd_max)))
            self._guard_speed(qd)

    def _guard_speed(self, qd: np.ndarray) -> None:
        """The camera's measured linear speed (``qd`` (dof,) [rad/s] through the camera
        Jacobian) against ``SPEED_GUARD`` x the bound; past it, a safe stop."""
        J = self.servo.camera.camera_jacobian(np.asarray(self.robot.joint_positions(), float))
        v = float(np.linalg.norm(np.asarray(J, float)[:3] @ qd))
        bound = float(self.task.controller.max_speed_m_s)
        if v > SPEED_GUARD * bound:
            raise SpeedExceeded(
                f"safe stop: the camera moves at {v:.3f} m/s by the measured joint speeds, "
                f"over {SPEED_GUARD:g} x the {bound:g} m/s bound"
            )

    def _score(self, wall_s: float, *, stopped: bool = False) -> None:
        """The report's scores; a stopped run (safe stop, crash) is never a success."""
        L = self.log
        obs_alpha = bool(self.goal is not None and self.goal.alpha_observable)
        final: dict[str, Any] = {}
        conv_t = None
        success = None
        if self.scoring is not None and L.pose:
            final, conv_t, success = convergence(
                self.scoring.truth().error, L, self.task.success, obs_alpha=obs_alpha,
                stopped=stopped,
            )  # fmt: skip
        errs = {k: np.asarray(v, float) for k, v in L.errors.items()}
        self.report.update(
            success=success,
            final_pose_error=final or None,
            final_feature_errors={k: float(v[-1]) for k, v in errs.items() if v.size},
            convergence_time_s=conv_t,
            overshoot={
                k: overshoot(v[np.isfinite(v)], OVERSHOOT_FLOOR[k])
                for k, v in errs.items()
                if np.isfinite(v).any()
            },
            alpha_controlled_ticks=int(np.sum(L.alpha_controlled)),
            ticks=len(L.t),
            infeasible_ticks=int(sum(x not in ("optimal", "no region") for x in L.status)),
            perception=perception_record(self.chain, L),
            safety=safety_record(
                L.cam_pos,
                L.qd_ratio,
                dt_s=self.clock.control_period_s,
                bound_m_s=float(self.task.controller.max_speed_m_s),
                robot=self.robot,
            ),
            tick_ms=percentiles_ms(L.tick_s),
            qp_ms=percentiles_ms(L.qp_s),
            perception_ms=percentiles_ms(L.perception_s),
            sim_time_s=L.t[-1] if L.t else 0.0,
            wall_time_s=wall_s,
        )


def _region(frame: ChainFrame) -> np.ndarray:
    """(H, W) bool region O of a frame (the mask, or the matched region's raster)."""
    r = frame.region if frame.region is not None else frame.mask
    assert r is not None
    return r


def port_report(out_dir, **initial: Any) -> ReportWriter:
    """A ReportWriter carrying only the eye-in-hand fields (not the stereo ones)."""
    rep = ReportWriter(out_dir, **initial)
    for k in REPORT_FIELDS:
        if k not in initial and k not in ("success", "sim_time_s", "wall_time_s", "seed"):
            rep.data.pop(k, None)
    return rep
