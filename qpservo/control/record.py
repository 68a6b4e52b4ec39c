"""What one controller tick did: status, timings, rows, errors, the command."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qpservo.qp import QPResult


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
