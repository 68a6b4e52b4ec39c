"""Ground truth and the success test of the simulated peg-in-hole (scoring only).

:class:`ContactMonitor` runs after every physics step: the peg-fixture contact force, when
insertion begins (the peg point a little below the rim and inside the clearance), the
largest force before it, the largest force of the descent (from the rim crossing to the
release, :data:`RIM_BAND_M`) and the protective stop. :func:`peg_state`, :func:`truth` and
:func:`success` read the episode's outcome; the controller never sees any of this.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from qpservo.interfaces import SuccessReport, Truth
from relations.names import VIEWS

if TYPE_CHECKING:
    from sim.world import World

#: the descent begins when the peg point comes within this of the rim plane [m] (so a peg
#: resting on the rim, its point a hair above the rim plane, counts as descending)
RIM_BAND_M = 0.001


def peg_state(world: World) -> tuple[float, float, float]:
    """(insertion depth below the rim [m], lateral offset from the hole axis [m], tilt [rad])."""
    d, ids = world.data, world.ids
    hole = d.site_xpos[ids.hole_site]
    Rh = d.xmat[ids.fixture_body].reshape(3, 3)
    rel = Rh.T @ (d.site_xpos[ids.peg_site] - hole)
    z_peg = d.xmat[ids.peg_body].reshape(3, 3)[:, 2]  # top -> bottom
    tilt = math.acos(float(np.clip(-z_peg @ Rh[:, 2], -1.0, 1.0)))
    return float(-rel[2]), float(np.hypot(rel[0], rel[1])), tilt


class ContactMonitor:
    """Peg-fixture contact forces and the start of insertion, step by step."""

    def __init__(self, world: World) -> None:
        self.world = world
        self.reset()

    def reset(self) -> None:
        self.insertion_t: float | None = None
        self.max_f_pre = 0.0  # largest force before insertion began [N]
        self.max_f = 0.0  # largest force [N]
        self.last_force = 0.0  # [N]
        self.rim_t: float | None = None  # when the peg point came within RIM_BAND_M of the rim
        self.max_f_descent = 0.0  # largest force from the rim crossing to the release [N]

    def _force(self) -> float:
        m, d, ids = self.world.model, self.world.data, self.world.ids
        if not d.ncon:
            return 0.0
        g = d.contact.geom[: d.ncon]
        sel = (ids.is_peg[g[:, 0]] & ids.is_fix[g[:, 1]]) | (
            ids.is_peg[g[:, 1]] & ids.is_fix[g[:, 0]]
        )
        f = 0.0
        if np.any(sel):
            out = np.zeros(6)
            for i in np.flatnonzero(sel):
                mujoco.mj_contactForce(m, d, int(i), out)
                f += abs(out[0])
        return f

    def after_step(self) -> None:
        w = self.world
        scene = w.task.scene
        f = self._force()
        self.last_force = f
        if self.insertion_t is None:
            depth, lateral, _ = peg_state(w)
            inside = lateral <= w.clearance_m + 1e-3
            if inside and depth >= scene.success.insertion_start_depth_m:
                self.insertion_t = w.now()
            else:
                self.max_f_pre = max(self.max_f_pre, f)
        if w.arm.released_at is None:  # holding the peg: the floor impact after release is not
            if self.rim_t is None and peg_state(w)[0] >= -RIM_BAND_M:
                self.rim_t = w.now()
            if self.rim_t is not None:
                self.max_f_descent = max(self.max_f_descent, f)
        self.max_f = max(self.max_f, f)
        limit = scene.protective_stop_N
        if limit > 0 and f > limit and not w.arm.stopped:
            w.arm.protective_stop()

    def mark_insertion_started(self) -> None:
        if self.insertion_t is None:
            self.insertion_t = self.world.now()


def truth(world: World) -> Truth:
    """Ground truth now."""
    d, ids, mon = world.data, world.ids, world.monitor
    peg = d.site_xpos[ids.peg_site].copy()
    hole = d.site_xpos[ids.hole_site].copy()
    depth, lateral, tilt = peg_state(world)
    return Truth(
        time_s=world.now(),
        peg_point=peg,
        hole_point=hole,
        peg_px={s: world.project(s, peg) for s in VIEWS},
        hole_px={s: world.project(s, hole) for s in VIEWS},
        contact_force_N=float(mon.last_force),
        insertion_depth_m=depth,
        lateral_offset_m=lateral,
        peg_tilt_rad=tilt,
        grasped=world.arm.grasped,
        insertion_started=mon.insertion_t is not None,
        max_force_before_insertion_N=float(mon.max_f_pre),
        protective_stop=world.arm.stopped,
    )


def _reasons(world: World, depth: float, lateral: float, tilt: float, speed: float) -> list[str]:
    cfg, mon, arm = world.task.scene.success, world.monitor, world.arm
    reasons = []
    if arm.grasped:
        reasons.append("peg not released")
    if lateral > world.clearance_m + 1e-3:
        reasons.append(f"peg not in the hole (axis {lateral * 1e3:.1f} mm from the hole's axis)")
    elif depth < cfg.depth_m:
        reasons.append(f"depth {depth * 1e3:.1f} mm < {cfg.depth_m * 1e3:.1f} mm")
    if tilt > cfg.tilt_max_rad:
        reasons.append(f"tilt {math.degrees(tilt):.1f} deg > bound")
    if mon.max_f_pre > cfg.contact_force_N:
        reasons.append(
            f"peg-fixture contact {mon.max_f_pre:.2f} N before insertion began "
            f"(> {cfg.contact_force_N} N)"
        )
    if mon.max_f_descent > cfg.descent_force_max_N:
        reasons.append(
            f"peg-fixture force {mon.max_f_descent:.1f} N during the descent "
            f"(> {cfg.descent_force_max_N:g} N: pushed through the contact, not inserted)"
        )
    if arm.stopped:
        reasons.append(
            f"protective stop (peg-fixture force > {world.task.scene.protective_stop_N} N)"
        )
    if speed >= 0.01:
        reasons.append(f"peg still moving ({speed:.3f} m/s)")
    return reasons


def success(world: World, *, settle: bool = True) -> SuccessReport:
    """Score the episode. With ``settle``, physics runs (robot commanded still) until
    ``scene.success.settle_s`` has passed since the release."""
    cfg, d, arm, mon = world.task.scene.success, world.data, world.arm, world.monitor
    if settle and arm.released_at is not None:
        arm.qd_cmd = np.zeros(6)
        remaining = cfg.settle_s - (d.time - arm.released_at)
        if remaining > 0:
            world.step_physics(int(math.ceil(remaining / world.physics_dt)))
    depth, lateral, tilt = peg_state(world)
    v = world.ids.peg_free_v
    speed = float(np.linalg.norm(d.qvel[v : v + 3]))
    reasons = _reasons(world, depth, lateral, tilt, speed)
    t_ins = None if mon.insertion_t is None else float(mon.insertion_t)
    return SuccessReport(
        success=not reasons,
        depth_m=depth,
        tilt_rad=tilt,
        lateral_offset_m=lateral,
        released=not arm.grasped,
        at_rest=speed < 0.01,
        collision_before_insertion=bool(mon.max_f_pre > cfg.contact_force_N),
        max_force_before_insertion_N=float(mon.max_f_pre),
        max_force_N=float(mon.max_f),
        max_descent_force_N=float(mon.max_f_descent),
        insertion_started_s=t_ins,
        reasons=tuple(reasons),
        protective_stop=arm.stopped,
    )
