"""What one control tick servos to."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qpservo.qp.relation_barrier import as_inequalities
from relations.names import COLUMNS


@dataclass(frozen=True)
class Goal:
    """Per-view pixel targets ``y_star`` ``{side: (2,)}``, the relation rows kept
    (``A s <= b`` over the relation columns, ``A`` (m, 8)), an optional error mask per
    view, a Cartesian feed-forward velocity (insertion) [m/s] and the measured yaw."""

    y_star: Mapping[str, np.ndarray]
    A: np.ndarray = field(default_factory=lambda: np.zeros((0, len(COLUMNS))))
    b: np.ndarray = field(default_factory=lambda: np.zeros(0))
    mask: Mapping[str, np.ndarray] | None = None
    feedforward_m_s: np.ndarray | None = None
    name: str = ""
    #: the peg's yaw relative to the opening measured this tick [rad] (about the hole's
    #: axis, ``qpservo.perception.yaw``), servoed to zero; None: the orientation is held
    yaw_rad: float | None = None
    #: the phase holds the yaw whatever is measured (insertion below the rim)
    hold_yaw: bool = False
    #: per view, the image coordinates (u, v flags) the feed-forward must leave unchanged
    #: (``qpservo.control.feedforward``); None: those the mask servoes
    neutral: Mapping[str, np.ndarray] | None = None

    @classmethod
    def with_relations(cls, y_star: Mapping[str, np.ndarray], compiled: Any, **kw) -> Goal:
        """A goal keeping a ``relations.Compiled``'s inequalities (or an ``(A, b)`` pair)."""
        A, b = as_inequalities(compiled)
        return cls(y_star, A, b, **kw)
