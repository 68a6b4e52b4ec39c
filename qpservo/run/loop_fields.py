"""The report's figures of a finished stereo loop (``qpservo.run.episode.Episode``): the
phases, the tick series' statistics, how it stopped, and what the safety layer, the frame
stream and the measurement counted on the way."""

from __future__ import annotations

import time
from typing import Any


def loop_fields(ep: Any, t_end: float, stop: Any, moved: list) -> dict[str, Any]:
    """``ep``: the Episode; ``t_end`` its end [s sim]; ``stop`` the
    :class:`~qpservo.run.safety.StopRecord` of its exit; ``moved`` the camera motions seen."""
    m = ep.measurement
    return {
        "phases": ep.phases,
        **ep.metrics.fields(m.perception_s if m is not None else []),
        "sim_time_s": t_end,
        "stop": stop,
        "watchdog_trips_s": list(ep.watchdog.trips),
        "blind_holds": ep.blind.holds,
        "camera_moved": [e.as_dict() for e in moved],
        "lost_frames": m.lost_frames if m is not None else 0,
        "stale_frames": m.gate.stale_frames if m is not None else 0,
        "reach_relaxed_ticks": ep.reach_relaxed_ticks,
        **ep.frames.fields(),
        **ep.guard.fields(),
        **ep.infeasible.fields(),
        "wall_time_s": time.perf_counter() - ep.wall_start,
    }
