"""Infeasible ticks made explicit: counted per phase, and a stop when they persist.

The least-violating QP keeps every hard row (joint limits, speed, field of view, orientation)
and gives way only on the relation rows, by the least it can. That is the right motion for
a few ticks, e.g. while the peg is brought into a region it started outside of (the slack
shrinks every tick). When the relation rows stay unmet (the slack does not shrink), the
relations cannot be satisfied from here: :class:`InfeasibilityMonitor` says so, naming the
rows and their slack [px], and the loop stops the arm. A tick whose hard rows conflict
(``failed``) stops at once.
"""

from __future__ import annotations

from collections import Counter
from typing import Any, Literal

Policy = Literal["stop", "least_violating"]


class InfeasibilityMonitor:
    """``policy='stop'``: a reason to stop after ``persist_s`` [s] of consecutive
    infeasible ticks whose largest slack has not fallen below ``progress`` times its value
    at the streak's start; ``'least_violating'``: only count (and stop on ``failed``)."""

    def __init__(self, *, policy: Policy = "stop", persist_s: float = 0.5, progress: float = 0.5):
        if policy not in ("stop", "least_violating"):
            raise ValueError(f"policy must be 'stop' or 'least_violating', got {policy!r}")
        self.policy, self.persist_s, self.progress = policy, float(persist_s), float(progress)
        self.by_phase: Counter[str] = Counter()
        self._start: tuple[float, float] | None = None  # (t, largest slack [px]) at the start

    def on_tick(self, t: float, phase: str, rec: Any) -> str | None:
        """Count ``rec`` (a :class:`~qpservo.control.record.TickRecord`); a stop reason or None."""
        if rec.status == "optimal":
            self._start = None
            return None
        self.by_phase[phase] += 1
        if rec.status == "failed":
            return (
                f"QP failed at t={t:.2f}s in phase {phase!r}: the hard rows conflict "
                f"({'; '.join(rec.result.violated) or rec.solver_status})"
            )
        slack = max(rec.slack_px.values(), default=0.0)
        if self._start is None:
            self._start = (t, slack)
        t0, slack0 = self._start
        if self.policy != "stop" or t - t0 < self.persist_s or slack < self.progress * slack0:
            return None
        rows = ", ".join(f"{k} ({v:.1f} px)" for k, v in sorted(rec.slack_px.items()))
        return (
            f"infeasible relations in phase {phase!r} for {t - t0:.2f} s (t={t:.2f}s): "
            f"violated rows {rows or '-'}; widen the relation or check the selection"
        )

    def fields(self) -> dict[str, Any]:
        return {"infeasible_ticks_by_phase": dict(self.by_phase)}
