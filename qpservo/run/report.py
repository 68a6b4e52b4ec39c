"""An episode's report: measured figures, written so that nothing is lost on a crash.

``ReportWriter`` holds the report as a plain dict and writes ``report.json``
atomically (temporary file + rename) whenever asked, so a crash or Ctrl-C inside a
run still leaves the last complete state plus the reason the run stopped.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

REPORT_FIELDS = (
    "success",
    "phases",
    "sse_px",
    "true_sse_px",
    "true_sse_literal_px",
    "alignment_end_error_px",
    "true_alignment_end_error_px",
    "align_error_mm",
    "insertion_depth_mm",
    "max_descent_force_N",
    "max_constraint_violation_px",
    "collisions_before_insertion",
    "tick_ms",
    "qp_ms",
    "render_ms",
    "sim_time_s",
    "wall_time_s",
    "selector",
    "estimate_error",
    "seed",
    "version",
)
# the fields a replayed run need not reproduce: the machine's timings, the episode's
# identity, the per-phase log (its times), and the collision count (kept out so far)
NOT_REPRODUCED = (
    "phases", "collisions_before_insertion", "tick_ms", "qp_ms", "render_ms",
    "wall_time_s", "selector", "seed", "version",
)  # fmt: skip
# the fields that do not depend on the machine: a replayed run must reproduce them exactly
REPRODUCIBLE_FIELDS = tuple(f for f in REPORT_FIELDS if f not in NOT_REPRODUCED)


def _jsonable(value: Any) -> Any:
    """numpy scalars/arrays and non-finite floats to plain JSON values (NaN -> null)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    return value


def percentiles_ms(samples_s: list[float]) -> dict[str, float | None]:
    """{'median', 'p99'} of durations given in seconds, in milliseconds."""
    if not samples_s:
        return {"median": None, "p99": None}
    a = np.asarray(samples_s) * 1e3
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99))}


def write_json_atomic(path: str | Path, data: Any) -> None:
    """Write ``data`` as JSON to ``path`` via a temporary file in the same folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name, suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(_jsonable(data), f, indent=2, allow_nan=False)
            f.write("\n")
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class ReportWriter:
    """Accumulates report fields and flushes them to ``out_dir/report.json``."""

    def __init__(self, out_dir: str | Path | None, **initial: Any) -> None:
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.data: dict[str, Any] = {k: None for k in REPORT_FIELDS}
        self.data.update(status="running", stop_reason=None)
        self.data.update(initial)

    def update(self, **fields: Any) -> None:
        self.data.update(fields)

    def flush(self) -> None:
        if self.out_dir is not None:
            write_json_atomic(self.out_dir / "report.json", self.data)

    def finish(self, status: str, reason: str | None = None) -> dict[str, Any]:
        """Mark the run finished ('ok', 'failed', 'crashed', 'interrupted') and write it."""
        self.data.update(status=status, stop_reason=reason)
        self.flush()
        return _jsonable(self.data)
