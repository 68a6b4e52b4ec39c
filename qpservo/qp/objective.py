"""The QP objective: stay close to the nominal joint velocity."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from qpservo.qp.types import Objective


def velocity_tracking(
    qd_nom: np.ndarray, *, weight: np.ndarray | None = None, regularisation: float = 1e-6
) -> Objective:
    """``min 1/2 ||qd - qd_nom||^2_W`` as ``Objective(H = W + eps I, c = -W qd_nom)``.

    ``weight`` (n, n) or (n,) defaults to the identity (joint-space distance)."""
    n = qd_nom.shape[0]
    if weight is None:
        W = _scaled_identity(n, 1.0)
    else:
        W = np.asarray(weight, float)
        if W.ndim == 1:
            W = np.diag(W)
    # W + regularisation * I: the identity's zeros leave the off-diagonal exactly as is
    return Objective(W + _scaled_identity(n, regularisation), -np.dot(W, qd_nom))


@lru_cache(maxsize=16)
def _scaled_identity(n: int, scale: float) -> np.ndarray:
    a = scale * np.eye(n)
    a.setflags(write=False)
    return a
