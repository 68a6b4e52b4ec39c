"""What one controller tick did: status, timings, rows, errors, the command."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qpservo.model.camera import SIDES
from qpservo.qp import QPProblem, QPResult


@dataclass(frozen=True)
class TickRecord:
    """Log record of one tick (the rows' labels are made only when asked for)."""

    status: str  # optimal | infeasible | failed
    solver_status: str
    solve_time_s: float
    build_time_s: float
    tick_time_s: float
    result: QPResult
    max_slack: float  # largest slack of the least-violating QP [units of qd]
    slack_px: dict[str, float]  # per row with slack: the slack in the row's own units
    max_violation: float
    depth_m: dict[str, float]  # estimated depth per view [m]
    error_px: dict[str, float]  # ||y - y*|| per view [px]
    barrier_min_px: float  # smallest relation value h = b - A s (inf when none) [px]
    qd: np.ndarray  # (n,) the command [rad/s]
    qd_nom: np.ndarray  # (n,) the nominal law's joint velocity [rad/s]
    #: the hard rows conflicted within one tick's reach; planned without the reach row
    reach_relaxed: bool = False
    #: the measured relative yaw servoed this tick [rad] (None: orientation held)
    yaw_rad: float | None = None
    #: the commanded rate about the hole's axis [rad/s]
    yaw_rate_rad_s: float = 0.0

    @property
    def active(self) -> tuple[str, ...]:
        """Labels of the inequality rows holding with equality."""
        return self.result.active

    @property
    def violated(self) -> tuple[str, ...]:
        """Labels of the rows the command violates (infeasible ticks)."""
        return self.result.violated


def tick_record(
    res: QPResult,
    problem: QPProblem,
    depth: np.ndarray,
    dY: np.ndarray,
    qd_nom: np.ndarray,
    times: tuple[float, float, float, float],
    barrier_values: np.ndarray | None,
    reach_relaxed: bool = False,
) -> TickRecord:
    """The tick's record: ``depth`` (2,) [m] and ``dY`` (2, 2) [px] per view in
    :data:`SIDES` order; ``times`` (start, nominal done, built, solved) [s, perf_counter];
    ``barrier_values`` the relation values ``b - A s`` (m,) [px] the rows computed (None:
    no relation rows)."""
    t0, t1, t2, t3 = times
    hv = barrier_values
    hmin = float(np.minimum.reduce(hv)) if hv is not None and hv.size else float("inf")
    if res.status == "optimal":  # no slack
        max_slack, slack_px = 0.0, {}
    else:
        max_slack = float(np.max(res.slack)) if res.slack.size else 0.0
        slack_px = {
            problem.labels[i]: float(res.slack[i] * problem.row_scale[i])
            for i in np.flatnonzero(res.slack > 0)
        }
    ul, vl, ur, vr = dY.ravel().tolist()
    zl, zr = depth.tolist()
    return TickRecord(
        status=res.status,
        solver_status=res.solver_status,
        solve_time_s=t3 - t2,
        build_time_s=t2 - t1,
        tick_time_s=t3 - t0,
        result=res,
        max_slack=max_slack,
        slack_px=slack_px,
        max_violation=res.max_violation,
        depth_m={SIDES[0]: zl, SIDES[1]: zr},
        error_px={
            SIDES[0]: math.sqrt(ul * ul + vl * vl),
            SIDES[1]: math.sqrt(ur * ur + vr * vr),
        },
        barrier_min_px=hmin,
        qd=res.x,
        qd_nom=qd_nom,
        reach_relaxed=reach_relaxed,
    )
