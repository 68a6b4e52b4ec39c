"""``qpservo run TASK --world ur_rtde --dry-run``: what a run would command, connecting to
nothing (no ur_rtde import, no camera opened). Plain text, one section per concern."""

from __future__ import annotations

from typing import Any

import numpy as np

from qpservo.model.camera import SIDES
from qpservo.run.safety import SafetySettings
from qpservo.worlds.ur_rtde.rig import camera_guesses


def plan_text(task: Any, image_size: tuple[int, int]) -> str:
    """The plan of a run of ``task`` on the real cell at ``image_size`` (width, height)."""
    hw, scene, ctrl = task.hardware, task.scene, task.controller
    safety = SafetySettings()
    host = hw.robot_host or "NOT SET (hardware.robot_host; required to connect)"
    lines = [
        f"dry run of task {task.name!r} on a UR3e over RTDE (nothing is connected)",
        "",
        "robot",
        f"  host                 {host}",
        f"  RTDE rate            {hw.rtde_frequency_hz:g} Hz",
        f"  control rate         {hw.control_hz:g} Hz (wall time, period "
        f"{1e3 / hw.control_hz:.1f} ms)",
        f"  command              speedJ(qd, {scene.accel_limit_rad_s2:g} rad/s^2, "
        f"{1 / hw.control_hz:.4f} s) every tick",
        f"  joint speed bound    {hw.max_joint_speed_rad_s:g} rad/s (a faster command is "
        "scaled down as a whole)",
        f"  Cartesian speed      {ctrl.max_speed_m_s:g} m/s (QP rows)",
        f"  tracked point        {_vec(hw.peg_point_offset_m)} m in tool0",
        f"  gripper              {_gripper(hw.gripper)}",
        "",
        "safety (as in simulation)",
        f"  stop                 speedStop({safety.stop_deceleration_rad_s2:g} rad/s^2) on "
        "every exit, then wait until joints < "
        f"{safety.still_speed_rad_s:g} rad/s (<= {safety.still_timeout_s:g} s)",
        f"  loop watchdog        {safety.watchdog_timeout_s:g} s without a command -> "
        "speedStop (per tick and from a wall-clock thread)",
        f"  controller watchdog  setWatchdog({hw.controller_watchdog_hz:g} Hz), kicked "
        "every tick (a killed process stops the arm)",
        f"  contact force        |F_tcp| > {safety.contact_limit_N:g} N before insertion, "
        f"> {safety.contact_limit_insertion_N:g} N during insertion -> stop",
        "  protective stop      isProtectiveStopped()/isEmergencyStopped() every tick "
        + ("-> the run ends as failed" if hw.protective_stop_check else "(disabled)"),
        "  signals              Ctrl-C / SIGTERM -> the same stop, report written",
        "  at close             speedStop, stopScript, disconnect (control, receive)",
        "",
        f"cameras ({image_size[0]}x{image_size[1]}, grabbed together, grabs <= "
        f"{hw.max_grab_skew_s * 1e3:g} ms apart, each <= {hw.max_grab_time_s:g} s)",
    ]
    lines += _camera_lines(hw, scene, image_size) + _phase_lines(task)
    lines += [
        "",
        "the arm starts where it stands: jog it to a start with the peg 10-15 cm from the",
        "hole, both in both views, before a run (docs/hardware.md)",
    ]
    return "\n".join(lines)


def _camera_lines(hw: Any, scene: Any, image_size: tuple[int, int]) -> list[str]:
    """Per camera: its source and the guess the estimator starts from."""
    lines = []
    cams = camera_guesses(hw, scene, image_size)
    for s in SIDES:
        cam, dev = cams[s], hw.cameras[s]
        lines += [
            f"  {s:<6} source {dev.source!r}",
            f"         guess: centre {_vec(cam.center)} m, f {cam.K[0, 0]:.1f} px"
            + ("" if dev.position_m is not None else " (rig of the task's scene)"),
        ]
        for row in cam.M:
            lines.append("         M  [" + " ".join(f"{x:9.3f}" for x in row) + "]")
    return lines


def _phase_lines(task: Any) -> list[str]:
    """The task's phases, one line each."""
    lines = ["", "phases"]
    for ph in task.phases:
        rel = ph.relation or (f"selector (template {ph.template!r})" if ph.from_selector else "-")
        lines.append(
            f"  {ph.name:<10} {ph.kind:<10} {rel}  (tolerance {ph.tolerance_px:g} px, "
            f"timeout {ph.timeout_s:g} s)"
        )
    return lines


def _vec(v: Any) -> str:
    return "(" + ", ".join(f"{x:.3f}" for x in np.asarray(v, float)) + ")"


def _gripper(g: Any) -> str:
    if g.kind == "none":
        return "none (the operator opens it at the release phase)"
    return f"standard digital output {g.output}, closed = {g.closed_level}"
