"""The QP objective: stay close to the nominal joint velocity."""

from __future__ import annotations

import numpy as np

from qpservo.qp.types import Objective


def velocity_tracking(
    qd_nom: np.ndarray, *, weight: np.ndarray | None = None, regularisation: float = 1e-6
) -> Objective:
    """``min 1/2 ||qd - qd_nom||^2_W`` as ``Objective(H = W + eps I, c = -W qd_nom)``.

    ``weight`` (n, n) or (n,) defaults to the identity (joint-space distance)."""
    n = qd_nom.shape[0]
    if weight is None:
        W = np.eye(n)
    else:
        W = np.diag(weight) if np.ndim(weight) == 1 else np.asarray(weight, float)
    H = np.array(W, dtype=float)  # W + regularisation * I, added on the diagonal only
    H.ravel()[:: n + 1] += regularisation
    c = W @ qd_nom
    c *= -1.0
    return Objective(H, c)
