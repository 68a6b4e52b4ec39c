"""An identification motion before approach: a small closed 3-D Lissajous curve of the
peg point, so the adaptive estimator sees samples spread in every direction.

A single tracked point only reveals the directions of ``M`` its motion spans; the servo's
own path to the hole is close to a straight line, so part of each camera estimate stays at
the rough guess (qpservo.model.estimator). The motion here is

    p(t) - p0 = A (1 - cos w t, 1 - cos 2 w t, 1 - cos 3 w t),   w = 2 pi / T,

in the robot's base frame (z up): it starts and ends at rest at ``p0``, never goes below
it (``1 - cos >= 0``: the peg only rises, away from the fixture) and spans ``2 A`` on each
axis; its speed is at most ``A w sqrt(14)``. It is a Cartesian feed-forward of the servo
(the image error is held at zero), so the QP's rows -- field of view, joint and speed
limits, the acceleration reach -- still bound every tick, and the estimator learns only
from fresh measurements as at any other tick.
"""

from __future__ import annotations

import math

import numpy as np

from qpservo.control.goal import Goal
from qpservo.phases.spec import PhaseSpec
from qpservo.run.phase_log import PhaseLog
from qpservo.settings.controller import IdentificationSettings

#: the motion's ticks, as the metrics and the infeasibility monitor see them
IDENTIFICATION = PhaseSpec("identification", "identification")


class IdentificationMotion:
    """``velocity(t)`` of the curve at ``t`` [s] since it began, (3,) [m/s]."""

    def __init__(self, settings: IdentificationSettings) -> None:
        self.duration_s = float(settings.duration_s)
        self.amplitude_m = float(settings.amplitude_m)
        if self.duration_s <= 0:
            raise ValueError("an identification motion needs duration_s > 0")
        self._w = 2.0 * math.pi / self.duration_s

    @property
    def peak_speed_m_s(self) -> float:
        """An upper bound of the curve's speed [m/s]."""
        return self.amplitude_m * self._w * math.sqrt(14.0)

    def displacement(self, t: float) -> np.ndarray:
        """``p(t) - p0`` (3,) [m] (zero outside ``[0, duration_s]``)."""
        if not 0.0 <= t <= self.duration_s:
            return np.zeros(3)
        k = np.arange(1, 4)
        return self.amplitude_m * (1.0 - np.cos(k * self._w * t))

    def velocity(self, t: float) -> np.ndarray:
        """``dp/dt`` (3,) [m/s] (zero outside ``[0, duration_s]``)."""
        if not 0.0 <= t <= self.duration_s:
            return np.zeros(3)
        k = np.arange(1, 4)
        return self.amplitude_m * self._w * k * np.sin(k * self._w * t)

    def goal(self, t: float, y_peg) -> Goal:
        """This tick's goal: hold the image error at zero (targets = the measured points)
        and move along the curve by feed-forward."""
        return Goal(
            {s: np.asarray(y)[:2].copy() for s, y in y_peg.items()},
            feedforward_m_s=self.velocity(t),
            name="identification",
        )


class IdentificationPhase:
    """The motion's place in one episode: it runs from the first tick asked for
    ``duration_s``, then never again; ``log`` gets it as the first phase entry."""

    def __init__(self, settings: IdentificationSettings, log: PhaseLog | None = None) -> None:
        self.motion = IdentificationMotion(settings)
        self.log = log
        self.t0: float | None = None  # loop time it began [s]
        self.done = False

    @property
    def reason(self) -> str:
        return f"{self.motion.duration_s:g} s identification motion done"

    def goal(self, t: float, y_peg) -> Goal | None:
        """This tick's goal while the motion runs; None from the tick it is over."""
        if self.done:
            return None
        if self.t0 is None:
            self.t0 = t
            if self.log is not None:
                self.log.begin(IDENTIFICATION.name, IDENTIFICATION.kind, t)
        if t - self.t0 < self.motion.duration_s:
            return self.motion.goal(t - self.t0, y_peg)
        self.done = True
        if self.log is not None:
            self.log.end(t, self.reason)
        return None
