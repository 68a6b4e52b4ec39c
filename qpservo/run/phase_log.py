"""The report's ``phases`` list: one entry a phase the episode reached.

Each entry holds the phase's name and kind, when it started and ended [s, sim time] and
why it ended; a scored run (the simulator) adds the camera estimates' relative error at its
end. The report file is flushed at every new phase, so a killed run still shows the phases
it reached.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from qpservo.run.report import ReportWriter


class PhaseLog:
    """``estimate_error()``: ``{side: relative error}`` of the estimates now, or None
    (no ground truth)."""

    def __init__(
        self, report: ReportWriter, *, estimate_error: Callable[[], dict] | None = None
    ) -> None:
        self.report = report
        self.estimate_error = estimate_error
        self.entries: list[dict[str, Any]] = []

    @property
    def current(self) -> str | None:
        """The last phase begun (ended or not), or None before the first."""
        return self.entries[-1]["name"] if self.entries else None

    @property
    def is_open(self) -> bool:
        return bool(self.entries) and self.entries[-1]["end_s"] is None

    def begin(self, name: str, kind: str, t: float) -> None:
        """A new entry from ``t`` [s]; the report is written out."""
        self.entries.append(
            {"name": name, "kind": kind, "start_s": t, "end_s": None, "reason": None}
        )
        self.report.update(phases=self.entries)
        self.report.flush()

    def end(self, t: float, reason: str | None, *, score: bool = True) -> None:
        """End the open entry (if any) at ``t`` [s] with ``reason``; with ``score`` and
        ground truth, the estimates' relative error at that moment."""
        if not self.is_open:
            return
        entry = self.entries[-1]
        entry["end_s"], entry["reason"] = t, reason
        if score and self.estimate_error is not None:
            entry["estimate_error"] = self.estimate_error()

    def follow(self, machine: Any, t: float) -> bool:
        """Keep up with the phase machine at ``t`` [s]: when its phase changed, end the
        last entry (with the machine's last event: its failure, or the last phase's
        completion reason) and begin the new one. Returns whether a phase began."""
        name, kind = machine.phase.name, machine.phase.kind
        if self.current == name:
            return False
        done = machine.completions
        self.end(t, machine.failed or (done[-1][2] if done else None))
        self.begin(name, kind, t)
        return True
