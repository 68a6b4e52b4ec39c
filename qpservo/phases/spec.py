"""A phase as the machine runs it: its compiled rows, target equalities and tolerances."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qpservo.errors import QPServoError
from qpservo.phases.settling import Settling
from qpservo.qp.relation_barrier import as_inequalities


class PhaseError(QPServoError, ValueError):
    """A phase's relations cannot produce a target (empty region, no equalities...)."""


@dataclass(frozen=True)
class PhaseSpec:
    """One phase: its kind, compiled rows over the 8 relation columns, completion rules."""

    name: str
    kind: str  # approach | alignment | insertion | release
    A: np.ndarray = field(default_factory=lambda: np.zeros((0, 8)))  # (m, 8)
    b: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (m,)
    Aeq: np.ndarray = field(default_factory=lambda: np.zeros((0, 8)))  # (k, 8)
    beq: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (k,)
    tolerance_px: float = 1.0
    dwell_s: float = 0.3
    timeout_s: float = 30.0
    #: once inside the tolerance, wait until the error has settled (None: end at once)
    settling: Settling | None = None

    @classmethod
    def from_compiled(cls, name: str, kind: str, compiled: Any | None, **kw) -> PhaseSpec:
        """From a ``relations.Compiled`` (``None`` for a phase without relation)."""
        if compiled is None:
            return cls(name, kind, **kw)
        A, b = as_inequalities(compiled)
        Aeq = np.asarray(getattr(compiled, "Aeq", np.zeros((0, 8))), float).reshape(-1, 8)
        beq = np.asarray(getattr(compiled, "beq", np.zeros(0)), float).reshape(-1)
        return cls(name, kind, A, b, Aeq, beq, **kw)
