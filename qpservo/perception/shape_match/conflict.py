"""Occlusion conflicts at full resolution: which pieces of the template's contour to trust.

An occluder's own edge can run a few pixels outside a hidden template edge, parallel to it
and of the same polarity (the synthetic bracket's arm under the occluding patch: the
patch's edge 3.2 px beyond the arm's end). On the upper pyramid levels that offset is below
a level pixel, so the coarse-to-fine fit reaches level 0 on a compromise: the hidden edge
pulled toward the occluder's, the visible edges that contradict it a pixel off (the
bracket's step edge 1.3 px, its hole's far side 0.9 px; scale 3 % long). Both the
compromise and the true pose are fixed points of the robust refinement (at the true pose
the occluder's edge lies outside the search window, at the compromise the contradicting
edges lie outside the robust cut), and eq. 2 prefers the compromise: it credits an edge a
pixel off almost fully and a hidden point not at all (measured 0.78 against 0.70).

So on level 0 a pose is tested against its alternatives. Each run of consecutive contour
points whose edges all lie more than ``CONFLICT_PX`` off on the same side (a piece of the
contour the fit disagrees with) is left out in turn and the pose refined without it; the
pose kept is the one with the most *support*: the share of template points with an image
edge (right polarity and direction, within the search window) weighted by a Gaussian of
their distance, sigma ``SUPPORT_PX`` - what the robust least squares maximises, not eq. 2.
An occluder hides (or mimics) contiguous pieces of contour, so the runs are the hypotheses
of what it hides; a pose with no such run is returned as it is, at the cost of one edge
search.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from qpservo.perception.shape_match.pyramid import Level, score
from qpservo.perception.shape_match.refine import dominant_sign, edge_offsets

CONFLICT_PX = 0.5  # an edge this far off the fitted contour [px] disagrees with the fit
SUPPORT_PX = 0.5  # the support's Gaussian tolerance [px] (the fit's noise is ~0.05 px)
MIN_RUN = 8  # a run shorter than this many points is noise, not a piece of contour
MAX_TRIES = 4  # the longest runs tried
SEARCH_PX = 2  # level 0's edge search window [px] (as the level-0 refinement's)


def conflicting_runs(e: np.ndarray, ok: np.ndarray, contour: np.ndarray) -> list[np.ndarray]:
    """Runs of consecutive points (index arrays) along each contour (ids (N,), points in
    order along it, closed) whose edge offsets e (N,) [px] (valid where ok (N,)) all
    exceed ``CONFLICT_PX`` with the same sign; runs of at least ``MIN_RUN`` points,
    longest first."""
    side = np.where(ok & (e > CONFLICT_PX), 1, 0) - np.where(ok & (e < -CONFLICT_PX), 1, 0)
    runs = []
    for c in np.unique(contour):
        idx = np.flatnonzero(contour == c)
        s = side[idx]
        if not s.any():
            continue
        change = np.flatnonzero(s != np.roll(s, 1))
        if len(change) == 0:  # the whole contour on one side
            runs.append(idx)
            continue
        s, idx = np.roll(s, -change[0]), np.roll(idx, -change[0])  # start at a change
        cuts = np.flatnonzero(np.diff(s)) + 1
        runs += [r for r, v in zip(np.split(idx, cuts), np.split(s, cuts), strict=True) if v[0]]
    return sorted((r for r in runs if len(r) >= MIN_RUN), key=len, reverse=True)


def _support(e: np.ndarray, ok: np.ndarray) -> float:
    return float(np.mean(np.where(ok, np.exp(-0.5 * (e / SUPPORT_PX) ** 2), 0.0)))


def support(level: Level, q: np.ndarray, m: np.ndarray, sign: float) -> float:
    """The share of template points, carried to q (N, 2) with normals m (N, 2) [level px],
    that find an image edge of polarity ``sign`` within ``SEARCH_PX``, each weighted
    exp(-d^2 / 2 SUPPORT_PX^2) by its distance d [px]: in [0, 1]."""
    return _support(*edge_offsets(level, q, m, search_px=SEARCH_PX, sign=sign))


def resolve_conflicts(
    level: Level,
    pts: np.ndarray,
    normals: np.ndarray,
    contour: np.ndarray,
    cand: np.ndarray,
    *,
    fit: Callable[[np.ndarray, np.ndarray | None], np.ndarray],
    place: Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
    sign: float,
    polarity: str,
    min_score: float,
) -> np.ndarray:
    """The level-0 candidate cand (a pose (5,) or an affine fit (6,)), or the best-supported
    alternative: cand refitted with one conflicting run of points trusted, then with all
    points robustly (see the module's doc); an alternative must keep eq. 2 (``polarity``)
    at ``min_score`` or above. pts, normals (N, 2) [px] and contour (N,): the template's
    level-0 points; place(cand, pts, normals) -> their image points and normals (N, 2);
    fit(cand, trusted (N,) bool or None) -> cand refined on this level."""
    q, m = place(cand, pts, normals)
    if sign == 0:
        sign = dominant_sign(level, q, m)
    e, ok = edge_offsets(level, q, m, search_px=SEARCH_PX, sign=sign)
    best, best_support = cand, _support(e, ok)
    for run in conflicting_runs(e, ok, contour)[:MAX_TRIES]:
        trusted = np.zeros(len(pts), bool)
        trusted[run] = True
        c = fit(fit(cand, trusted), None)  # fit the run's edges, then every point robustly
        q, m = place(c, pts, normals)
        s = support(level, q, m, sign)
        if s > best_support and float(score(level, q, m, polarity)) >= min_score:
            best, best_support = c, s
    return best
