"""When the episode loop gives up or moves on (:class:`LoopLimits`)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LoopLimits:
    """When the loop gives up or moves on."""

    max_time_s: float = 90.0  # episode time limit [s]
    release_wait_s: float = 0.5  # wait after opening the gripper [s]
    max_lost_frames: int = 45  # consecutive frames a view may be lost (the arm waits stopped)
    max_stale_frames: int = 3  # consecutive repeated frames before a view counts as lost
    occlusion_guard_px: float = 8.0  # dead-reckon the peg this close above the hole [px]
    progress_every_s: float = 0.5  # at most one progress line per this much sim time [s]
    camera_moved_px: float = 2.0  # hole point shift that means a camera moved [px]
    on_infeasible: str = "stop"  # persistent infeasible relations: stop | least_violating
    infeasible_persist_s: float = 0.5  # ... after this long without progress [s]
