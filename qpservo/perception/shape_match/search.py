"""find(): coarse exhaustive search on the top pyramid level (all poses at once, by FFT
correlation of the template's direction kernels with the image's unit-gradient field),
candidates tracked down the pyramid by least-squares refinement, pruned at every level,
and scored with eq. 2 at full resolution."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qpservo.perception.shape_match.coarse import coarse_candidates, scale_step
from qpservo.perception.shape_match.conflict import resolve_conflicts
from qpservo.perception.shape_match.keyed import similarity_fit, sweep
from qpservo.perception.shape_match.match import Match
from qpservo.perception.shape_match.model import ShapeModel
from qpservo.perception.shape_match.perspective import apply_homography, better_homography
from qpservo.perception.shape_match.pyramid import (
    POLARITIES,
    ShapeMatchError,
    build_pyramid,
    score,
    to_grey,
)
from qpservo.perception.shape_match.refine import (
    as_affine,
    carry,
    carry_affine,
    ellipse_axes,
    refine_affine,
    refine_pose,
)
from qpservo.perception.shape_match.region import Region

SAME_SIZE = 0.2  # candidates whose area scales differ by more (log ratio) are distinct
KEY_SEEN = 0.75  # a weakly keyed match whose key points score less: no angle (key hidden)
LEVEL0 = (5, 2)  # level 0's refinement: iterations, edge search window [px]


def _ranges(model: ShapeModel, angle_range_deg, scale_range):
    """-> angle range (2,) [rad], scale ranges (2, 2): rows x and y, columns low, high.
    scale_range is (low, high) for both axes or ((low_x, high_x), (low_y, high_y))."""
    a = model.angle_range_deg if angle_range_deg is None else tuple(map(float, angle_range_deg))
    s = np.array(model.scale_range if scale_range is None else scale_range, float)
    if s.shape == (2,):
        s = np.tile(s, (2, 1))
    if not (
        a[0] <= a[1]
        and s.shape == (2, 2)
        and np.all(0.05 <= s[:, 0])
        and np.all(s[:, 0] <= s[:, 1])
    ):
        raise ShapeMatchError(
            f"find: bad angle_range_deg {a} or scale_range {scale_range!r}: need (low, high) "
            "with low <= high, scales >= 0.05, as (low, high) or ((low_x, high_x), (low_y, high_y))"
        )
    return np.radians(a), s


def _crop(grey: np.ndarray, roi, margin: float):
    """The part of the image the search needs: the roi (where the reference point may
    lie) grown by the template's extent. -> (crop, offset (2,), roi in crop coords)."""
    h, w = grey.shape
    if roi is None:
        return grey, np.zeros(2), (0.0, 0.0, float(w), float(h))
    x, y, rw, rh = (float(v) for v in roi)
    if rw <= 0 or rh <= 0:
        raise ShapeMatchError(f"find: roi {roi!r} must be (x, y, w, h) with w, h > 0 [px]")
    x0, y0 = int(max(0, np.floor(x - margin))), int(max(0, np.floor(y - margin)))
    x1, y1 = int(min(w, np.ceil(x + rw + margin))), int(min(h, np.ceil(y + rh + margin)))
    if x1 - x0 < 8 or y1 - y0 < 8:
        raise ShapeMatchError(f"find: roi {roi!r} lies outside the {w}x{h} image")
    return grey[y0:y1, x0:x1], np.array([x0, y0], float), (x - x0, y - y0, rw, rh)


def _size(c: np.ndarray) -> float:
    """A candidate's area scale: sx sy for a pose (5,), |det a| for an affine fit (6,)."""
    return float(abs(c[3] * c[4]) if len(c) == 5 else abs(c[2] * c[5] - c[3] * c[4]))


def _same(a: np.ndarray, b: np.ndarray, min_dist: float) -> bool:
    """Two candidates are one if their positions are within min_dist, their sizes within
    ``SAME_SIZE`` (a ring's hypotheses one scale step apart are kept apart: with polarity
    "any" the template's outer edge on the ring's inner edge also fits) and (for poses,
    not affine fits) their angles within 0.3 rad: a keyed ring's angle hypotheses all sit
    at the same position."""
    if np.hypot(*(a[:2] - b[:2])) >= min_dist:
        return False
    if abs(np.log(max(_size(a), 1e-12) / max(_size(b), 1e-12))) > SAME_SIZE:
        return False
    return len(a) != 5 or abs(np.angle(np.exp(1j * (a[2] - b[2])))) < 0.3


def _prune(cands, scores, ranks, *, keep: int, min_dist: float, floor: float):
    """The best `keep` candidates (by rank) scoring at least `floor`, duplicates removed;
    -> (candidates, scores) in rank order."""
    order = np.argsort(-np.asarray(ranks))
    out: list[np.ndarray] = []
    sc: list[float] = []
    for i in order:
        if scores[i] < floor or len(out) >= keep:
            continue
        if not any(_same(cands[i], c, min_dist) for c in out):
            out.append(cands[i])
            sc.append(scores[i])
    return out, sc


@dataclass(frozen=True)
class _Plan:
    """What one search keeps fixed while it walks down the pyramid."""

    model: ShapeModel
    polarity: str
    arange: np.ndarray  # (2,) [rad]
    bounds: tuple[np.ndarray, np.ndarray]  # scale clamp (low (2,), high (2,))
    keep: int  # candidates kept per level
    floor: float  # coarse-level score floor
    min_score: float

    @property
    def fixed(self) -> bool:
        return not self.model.rotation_observable

    @property
    def sign(self) -> float:
        return 1.0 if self.polarity == "same" else 0.0


def _track_down(plan: _Plan, level, lp, lv: int, c, *, it: int, rad: int, affine: bool):
    """Refine one candidate on one level; -> (candidate, eq. 2 score on this level, rank).
    A weakly keyed template's hypotheses are ranked by score + the score of its key
    points alone (their share of eq. 2 is too small to tell the angle under occlusion)."""
    model, polarity = plan.model, plan.polarity
    if affine and model.rotation_weak and not model.anisotropic and lp.round.sum() >= 16:
        return similarity_fit(level, lp, c, it=it, rad=rad, sign=plan.sign, bounds=plan.bounds,
                              polarity=polarity)  # fmt: skip
    # a weakly keyed template's ellipse comes from its circular part (its key is not placed
    # yet); a symmetric one's from all its points
    weak_ellipse = affine and model.rotation_weak and lp.round.sum() >= 16
    sel = lp.round if weak_ellipse else slice(None)
    pts, nrm = lp.points[sel], lp.normals[sel]
    c = _fit(plan, level, pts, nrm, c, it=it, rad=rad, affine=affine, trusted=None)
    q, m = (_place_affine if affine else carry)(c, pts, nrm)
    s = float(score(level, q, m, polarity))
    if affine or not model.rotation_weak or not lp.key.any():
        return c, s, s
    return c, s, s + float(score(level, q[lp.key], m[lp.key], polarity))


def _settle(plan: _Plan, level, cands, scores):
    """The final candidates on level 0 checked for occlusion conflicts (see
    :mod:`conflict`; not every level-0 hypothesis: a keyed ring's wrong-angle ones show
    conflicts too, and testing them doubled the cold search's p95), re-scored and ordered
    by eq. 2, best first. -> (candidates, scores)."""
    lp = plan.model.levels[0]
    # a weakly keyed template's angle is its key's (the sweep's): held, else a refit on its
    # ring's runs turns it freely (a port frame under the hose: 75 deg off, key "seen")
    weak = plan.model.rotation_weak
    out, sc = [], []
    for c in cands:
        affine = len(c) == 6
        place = _place_affine if affine else carry

        def fit(cand: np.ndarray, trusted: np.ndarray | None, affine: bool = affine):
            return _fit(plan, level, lp.points, lp.normals, cand, it=LEVEL0[0], rad=LEVEL0[1],
                        affine=affine, trusted=trusted, hold_angle=weak)  # fmt: skip

        c = resolve_conflicts(
            level, lp.points, lp.normals, lp.contour, c, fit=fit, place=place, sign=plan.sign,
            polarity=plan.polarity, min_score=plan.min_score,
        )  # fmt: skip
        q, m = place(c, lp.points, lp.normals)
        out.append(c)
        sc.append(float(score(level, q, m, plan.polarity)))
    order = np.argsort(-np.asarray(sc), kind="stable")
    return [out[i] for i in order], [sc[i] for i in order]


def _place_affine(c: np.ndarray, pts: np.ndarray, nrm: np.ndarray):
    """An affine candidate [x, y, a11, a12, a21, a22]'s image points and normals."""
    return carry_affine(c[:2], c[2:].reshape(2, 2), pts, nrm)


def _fit(plan: _Plan, level, pts, nrm, c, *, it: int, rad: int, affine: bool, trusted,
         hold_angle: bool = False):  # fmt: skip
    """One candidate (an affine fit (6,) or a pose (5,), its angle held if hold_angle)
    refined on one level."""
    bounds = plan.bounds
    if affine:
        t, a = refine_affine(
            level, pts, nrm, c[:2], c[2:].reshape(2, 2), iterations=it, search_px=rad,
            sign=plan.sign, scale_bounds=(float(np.min(bounds[0])), float(np.max(bounds[1]))),
            trusted=trusted,
        )  # fmt: skip
        return np.concatenate([t, a.ravel()])
    p, _ = refine_pose(
        level, pts, nrm, c, iterations=it, search_px=rad, sign=plan.sign,
        fix_angle=plan.fixed or hold_angle, anisotropic=plan.model.anisotropic,
        scale_bounds=bounds, trusted=trusted,
    )  # fmt: skip
    return p


def _level_step(plan: _Plan, level, lv: int, top: int, cands):
    """Carry candidates to level lv, sweep the angle there if it is a keyed ring's sweep
    level, refine each, prune. -> (candidates, scores)."""
    model = plan.model
    lp = model.levels[lv]
    weak = model.rotation_weak
    sweep_at = min(model.sweep_level, top)
    if lv < top:
        cands = [np.concatenate([2 * c[:2], c[2:]]) for c in cands]
    if weak and lv == sweep_at:
        centre = model.symmetry_centre / 2**lv
        cands = [
            p
            for c in cands
            for p in sweep(
                level, lp, c[:2], c[2:].reshape(2, 2), centre, plan.arange, plan.polarity
            )
        ]
    it, rad = LEVEL0 if lv == 0 else (1 if lv == top else 2, 3)
    refined, scores, ranks = [], [], []
    for c in cands:
        p, sc, rank = _track_down(
            plan, level, lp, lv, c, it=it, rad=rad, affine=plan.fixed or (weak and lv > sweep_at)
        )
        refined.append(p)
        scores.append(sc)
        ranks.append(rank)
    floor = plan.min_score if lv == 0 else plan.floor
    return _prune(refined, scores, ranks, keep=plan.keep, min_dist=0.5 * lp.r_max, floor=floor)


def find_matches(
    model: ShapeModel,
    image: np.ndarray,
    *,
    min_score: float = 0.7,
    max_matches: int = 1,
    roi=None,
    polarity: str = "any",
    angle_range_deg=None,
    scale_range=None,
    min_contrast: float | None = None,
    greediness: float = 0.5,
    levels: int | None = None,
    perspective: bool = True,
    start: np.ndarray | None = None,
) -> list[Match]:
    """See :meth:`ShapeModel.find`. levels: how many pyramid levels to use (default all
    of the model's; tracking uses fewer, its window being small); perspective: refine a
    template with an observable rotation by a homography at the end (see
    :mod:`perspective`); start: a pose (5,) [x, y (image px), angle (rad), scale_x,
    scale_y] to refine down the pyramid instead of the top level's exhaustive search
    (tracking's first try, see :meth:`ShapeModel.track`)."""
    if polarity not in POLARITIES:
        raise ShapeMatchError(f"find: polarity must be one of {POLARITIES}, got {polarity!r}")
    if max_matches < 1 or not 0 < min_score <= 1 or not 0 <= greediness <= 1:
        raise ShapeMatchError(
            "find: need max_matches >= 1, 0 < min_score <= 1, 0 <= greediness <= 1"
        )
    arange, srange = _ranges(model, angle_range_deg, scale_range)
    crop, offset, roi_c = _crop(to_grey(image), roi, model.r_max * srange[:, 1].max() + 4)
    n_levels = model.n_levels if levels is None else int(np.clip(levels, 1, model.n_levels))
    pyr = build_pyramid(crop, n_levels, min_contrast=min_contrast)
    top = len(pyr) - 1
    plan = _Plan(
        model, polarity, arange, (srange[:, 0] - 0.02, srange[:, 1] + 0.02), max_matches + 3,
        greediness * min_score, min_score,
    )  # fmt: skip
    if start is None:
        cands, _ = coarse_candidates(
            model, pyr[top], top, arange, srange, polarity, roi_c, keep=plan.keep + 2,
            floor=plan.floor,
        )  # fmt: skip
        cands = _scale_neighbours(cands, scale_step(model, top), plan.bounds)
    else:  # the given pose, in the crop's top-level pixels
        p0 = np.array(start, float)
        cands = [np.concatenate([(p0[:2] - offset) / 2**top, p0[2:]])]
    if model.rotation_weak or plan.fixed:  # no usable angle yet (weak) or ever: fit affine
        cands = [as_affine(c) for c in cands]
    scores: list[float] = []
    for lv in range(top, -1, -1):
        cands, scores = _level_step(plan, pyr[lv], lv, top, cands)
    cands, scores = _final(cands, scores, max_matches, 0.5 * model.r_max)
    cands, scores = _settle(plan, pyr[0], cands, scores)
    return _matches(plan, pyr[0], cands, scores, offset, perspective=perspective)


def _matches(plan: _Plan, level, cands, scores, offset, *, perspective: bool) -> list[Match]:
    """The full-resolution candidates (poses (5,), or affine fits (6,) for a symmetric
    template) as Matches: a symmetric template's fit is its ellipse R(axis angle)
    diag(s1, s2); an observable rotation's pose gets its homography (``perspective``);
    a weakly keyed template's its key score."""
    model = plan.model
    if plan.fixed:
        cands = [np.array([*c[:2], *ellipse_axes(c[2:].reshape(2, 2))]) for c in cands]
    homs: list[np.ndarray | None] = [None] * len(cands)
    lp = model.levels[0]
    if perspective and not plan.fixed:
        homs = [
            better_homography(level, lp.points, lp.normals, c, plan.polarity, plan.sign)
            for c in cands
        ]
    keys = [_key_score(level, lp, c, plan.polarity) if model.rotation_weak else None for c in cands]
    return [
        _match(model, c, s, offset, plan.fixed, h, k)
        for c, s, h, k in zip(cands, scores, homs, keys, strict=True)
    ]


def _key_score(level, lp, pose: np.ndarray, polarity: str) -> float | None:
    """Eq. 2 of a weakly keyed template's key points alone at pose: below ``KEY_SEEN`` the
    key is hidden (an occluder over the port's hinge) and the match's angle is a guess."""
    if not lp.key.any():
        return None
    q, m = carry(pose, lp.points[lp.key], lp.normals[lp.key])
    return float(score(level, q, m, polarity))


def _scale_neighbours(cands, ds: float, bounds) -> list[np.ndarray]:
    """Each coarse candidate and its neighbours one scale step smaller and larger (both
    axes): on the top level a thin ring's inner and outer edges are a step or two apart,
    so with polarity "any" the best-scoring scale cell can be one off, outside the
    refinement's basin (the refuelling port at scale 1.14 found at 0.93); the levels below
    keep whichever refines best."""
    out = []
    for c in cands:
        out.append(c)
        for f in (-ds, ds):
            sc = c[3:5] + f
            if np.all(sc >= bounds[0]) and np.all(sc <= bounds[1]):
                out.append(np.concatenate([c[:3], sc]))
    return out


def _final(cands, scores, max_matches: int, min_dist: float):
    """Matches are distinct objects: the first (best-ranked) candidate per position, then
    ordered by eq. 2 score, best first."""
    out: list[np.ndarray] = []
    sc: list[float] = []
    for c, s in zip(cands, scores, strict=True):
        if all(np.hypot(*(c[:2] - o[:2])) >= min_dist for o in out):
            out.append(c)
            sc.append(s)
    order = np.argsort(-np.asarray(sc), kind="stable")[:max_matches]
    return [out[i] for i in order], [sc[i] for i in order]


def _match(
    model: ShapeModel, pose: np.ndarray, s: float, offset, fixed: bool, hom=None, key=None
) -> Match:
    pose = pose.copy()
    pose[:2] += offset
    if hom is not None:
        shift = np.eye(3)
        shift[:2, 2] = offset
        hom = shift @ hom
        pose[:2] = apply_homography(hom, np.zeros((1, 2)))[0]
    outer: list[np.ndarray] = []
    holes: list[np.ndarray] = []
    for poly, hole in model.contours:
        q = apply_homography(hom, poly) if hom is not None else carry(pose, poly, poly)[0]
        (holes if hole else outer).append(q)
    if np.linalg.det(np.diag(pose[3:5])) < 0:
        outer, holes = [o[::-1] for o in outer], [h[::-1] for h in holes]
    axes = float(np.degrees(np.angle(np.exp(1j * pose[2]))))
    hidden = key is not None and key < KEY_SEEN
    return Match(
        float(pose[0]),
        float(pose[1]),
        None if fixed or hidden else axes,
        float(pose[3]),
        float(pose[4]),
        s,
        (*outer, *holes),
        Region(tuple(outer), tuple(holes)),
        axes,
        hom,
        key,
    )
