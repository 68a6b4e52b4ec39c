"""When a servo phase has settled: the error's rate over a window, not a tolerance crossing.

A phase that ends as soon as its median error drops below ``tolerance_px`` reports the
tolerance as its steady state. With a :class:`Settling` rule the phase waits, once inside
the tolerance, until the error has stopped changing: the least-squares slope of the error
over the last ``window_s`` is below ``rate_px_s`` in magnitude. If that does not happen
within ``timeout_s`` of entering the tolerance, the phase ends anyway and its reason says
``settle timeout`` (a noisy or slowly drifting error is reported, not hidden).

With the law's exponential decay ``e(t) = e0 exp(-k t)`` the rate is ``k e``: at the
default gain ``k = 2 /s`` a rate bound of 0.3 px/s ends the phase near 0.15 px.

Example::

    rule = Settling(rate_px_s=0.3, window_s=0.6, timeout_s=3.0)
    rate = error_rate_px_s([(0.0, 1.0), (0.1, 0.8), (0.2, 0.6)])  # -2.0 px/s
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: the alignment phase's rule unless a task says otherwise
ALIGNMENT_SETTLING_RATE_PX_S = 0.3


@dataclass(frozen=True)
class Settling:
    """A phase is settled when ``|d err / dt| < rate_px_s`` over the last ``window_s`` [s];
    ``timeout_s`` [s] after entering the tolerance it ends regardless (reason: settle
    timeout)."""

    rate_px_s: float
    window_s: float = 0.6
    timeout_s: float = 3.0

    def __post_init__(self) -> None:
        for name in ("rate_px_s", "window_s", "timeout_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"Settling.{name} must be a positive number, got {v!r}")


def error_rate_px_s(samples: Sequence[tuple[float, float]]) -> float:
    """Least-squares slope [px/s] of ``(t [s], error [px])`` samples; ``nan`` with fewer than
    three samples or no time span."""
    if len(samples) < 3:
        return float("nan")
    t = np.array([s[0] for s in samples], float)
    e = np.array([s[1] for s in samples], float)
    dt = t - t.mean()
    den = float(dt @ dt)
    if den <= 0.0:
        return float("nan")
    return float(dt @ (e - e.mean()) / den)


def settled_reason(
    rule: Settling,
    samples: Sequence[tuple[float, float]],
    *,
    now_s: float,
    in_tol_since_s: float,
    median_px: float,
) -> str | None:
    """Why the phase ends under ``rule`` (settled, or the settle timeout), else None.

    ``samples``: ``(t, error)`` of the recent ticks, oldest first (at least ``window_s``
    of them for a settled verdict); ``in_tol_since_s``: when the tolerance was entered."""
    recent = [s for s in samples if s[0] >= now_s - rule.window_s]
    covered = bool(samples) and now_s - samples[0][0] >= 0.9 * rule.window_s  # tick jitter
    rate = error_rate_px_s(recent)
    if covered and np.isfinite(rate) and abs(rate) < rule.rate_px_s:
        return (
            f"settled: median error {median_px:.2f} px, rate {rate:+.2f} px/s "
            f"over {rule.window_s:g} s"
        )
    if now_s - in_tol_since_s >= rule.timeout_s:
        return (
            f"settle timeout: not settled {rule.timeout_s:g} s after entering the tolerance "
            f"(median error {median_px:.2f} px, rate {rate:+.2f} px/s)"
        )
    return None
