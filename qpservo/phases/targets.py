"""Where a phase servoes to: the point its DSL equalities define, or the point of its own
region nearest the next phase's target (``target_margin_px`` inside every row)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from qpservo.model.camera import SIDES, project, triangulate
from qpservo.phases.spec import PhaseError, PhaseSpec
from relations.names import HOLE_COLUMNS, PEG_COLUMNS

_PEG = np.array(PEG_COLUMNS)


_HOLE = np.array(HOLE_COLUMNS)


def _split(s8: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    return ({"left": s8[0:2], "right": s8[4:6]}, {"left": s8[2:4], "right": s8[6:8]})


def state_vector(y_peg: Mapping[str, np.ndarray], y_hole: Mapping[str, np.ndarray]) -> np.ndarray:
    return np.concatenate([np.r_[y_peg[s][:2], y_hole[s][:2]] for s in SIDES])


def equality_target(spec: PhaseSpec, y_peg, y_hole) -> np.ndarray | None:
    """Peg target (4,) ``[u_l, v_l, u_r, v_r]`` from the equalities, or None without any.
    Coordinates the equalities leave free keep their current (measured) value."""
    if spec.Aeq.shape[0] == 0:
        return None
    s = state_vector(y_peg, y_hole)
    Ap = spec.Aeq[:, _PEG]
    rhs = spec.beq - spec.Aeq[:, _HOLE] @ s[_HOLE]
    cur = s[_PEG]
    return cur + np.linalg.lstsq(Ap, rhs - Ap @ cur, rcond=None)[0]


def stereo_consistent(target: np.ndarray, Ms: Mapping[str, np.ndarray]) -> np.ndarray:
    """The reprojection (4,) ``[u_l, v_l, u_r, v_r]`` [px] by ``Ms`` {side: (3, 4)} of the
    3-D point that best explains ``target`` (4,) in both views (``camera.triangulate``:
    the least pixel reprojection error): the pair of pixels one 3-D point can reach. A
    target written per view ("30 px above the hole" in each) generally has none: ``30 px``
    is a different height in each view. Raises ValueError when the point falls behind a
    camera."""
    ys = {"left": target[0:2], "right": target[2:4]}
    X = triangulate(Ms, ys)
    return np.concatenate([project(Ms[s], X) for s in SIDES])


def region_target(spec: PhaseSpec, toward: np.ndarray, y_hole, *, margin_px: float) -> np.ndarray:
    """The point (4,) of the phase's region (``margin_px`` inside each row) nearest to
    ``toward`` (4,). Raises :class:`PhaseError` when the region is empty."""
    import daqp

    hole = np.concatenate([y_hole[s][:2] for s in SIDES])
    Ap = spec.A[:, _PEG]
    norms = np.linalg.norm(Ap, axis=1)
    rhs = spec.b - spec.A[:, _HOLE] @ hole
    const = norms < 1e-12  # rows about the hole only: a check, not a target constraint
    if np.any(rhs[const] < 0):
        i = int(np.flatnonzero(const & (rhs < 0))[0])
        raise PhaseError(
            f"phase {spec.name!r}: relation row {i} involves only the hole point and does "
            "not hold for the measured hole; fix the relation"
        )
    Ap, rhs, norms = Ap[~const], rhs[~const], norms[~const]
    if Ap.shape[0] == 0:
        return np.asarray(toward, float).copy()
    for margin in (margin_px, 0.5 * margin_px, 0.0):
        x, _, flag, _ = daqp.solve(
            np.eye(4),
            -toward,
            Ap,
            rhs - margin * norms,
            np.full(Ap.shape[0], -1e30),
            np.zeros(Ap.shape[0], np.int32),
        )
        if flag in (1, 2):
            return np.asarray(x)
    raise PhaseError(
        f"phase {spec.name!r}: its relation's region is empty for the measured hole point; "
        "loosen the relation's bounds"
    )
