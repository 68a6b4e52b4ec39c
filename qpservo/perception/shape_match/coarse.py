"""Exhaustive search on the top pyramid level, every pose of the grid at once.

The score of eq. 2 at every position is a correlation of the image's unit-gradient field
with a kernel holding the template's directions at its (bilinearly splatted) points, so
all poses are scored by one batched FFT. The field is spread by a small Gaussian so a
pose between grid steps still scores; "any" polarity uses the doubled-angle field
(cos 2 delta, a linear stand-in for |cos delta|). Angle and scale steps follow from the
template's size on this level (TOLERANCE_PX of point displacement per step).
"""

from __future__ import annotations

import cv2
import numpy as np

from qpservo.perception.shape_match.pyramid import Level
from qpservo.perception.shape_match.refine import carry_many

TOLERANCE_PX = 2.0
SPREAD_SIGMA_PX = 1.0
MAX_CACHE = 4  # cached pose batches (one per image size and polarity kind)
MAX_POSES = 4096  # cached single-pose kernels per level and image size


def _cells(lo: float, hi: float, origin: float, step: float) -> np.ndarray:
    """Indices j of the lattice cells [origin + j step, origin + (j + 1) step] that meet
    [lo, hi] (at least one)."""
    j0 = int(np.floor((lo - origin) / step + 1e-9))
    j1 = max(int(np.ceil((hi - origin) / step - 1e-9)) - 1, j0)
    return np.arange(j0, j1 + 1)


def scale_step(model, lv: int) -> float:
    """The scale lattice's step on level lv (TOLERANCE_PX at the template's radius)."""
    r = max(model.levels[lv].r_max, 1.0)
    s0, s1 = model.scale_range
    return (s1 - s0) / max(1, int(np.ceil((s1 - s0) / (TOLERANCE_PX / r) - 1e-9)))


def pose_grid(model, lv: int, arange, srange) -> tuple[np.ndarray, np.ndarray]:
    """Poses (P, 5) [0, 0, angle_rad, sx, sy] searched on level lv, and their lattice
    keys (P, 3) int. The lattice is fixed per model and level (angles k * 2 pi / n, scales
    in cells of the model's scale range), so a tracking window's poses are cached."""
    r = max(model.levels[lv].r_max, 1.0)
    n_full = int(np.ceil(2 * np.pi / (TOLERANCE_PX / r)))
    da = 2 * np.pi / n_full
    if not model.rotation_observable:
        ka = np.zeros(1, int)
    elif model.rotation_weak:
        ka = np.array([int(np.round(0.5 * (arange[0] + arange[1]) / da))])
    elif arange[1] - arange[0] >= 2 * np.pi - 1e-9:
        ka = np.arange(n_full)
    else:
        ka = _cells(arange[0] + da / 2, arange[1] + da / 2, 0.0, da)
    s0, _ = model.scale_range
    ds = scale_step(model, lv)
    if model.anisotropic:
        kx = _cells(srange[0, 0], srange[0, 1], s0, ds)
        ky = _cells(srange[1, 0], srange[1, 1], s0, ds)
        jx, jy = (g.ravel() for g in np.meshgrid(kx, ky, indexing="ij"))
    else:
        jx = jy = _cells(srange[:, 0].min(), srange[:, 1].max(), s0, ds)
    kk = np.repeat(ka, len(jx))
    keys = np.column_stack([kk % n_full, np.tile(jx, len(ka)), np.tile(jy, len(ka))])
    poses = np.column_stack([np.zeros((len(keys), 2)), kk * da, s0 + (keys[:, 1:] + 0.5) * ds])
    return poses, keys


def _build(model, lv: int, poses: np.ndarray, shape, doubled: bool) -> np.ndarray:
    """conj FFT of the direction kernels of poses, (2, P, Hp, Wp//2+1) complex64."""
    hp, wp = shape
    lp = model.levels[lv]
    q, m = carry_many(poses, lp.points, lp.normals)
    if doubled:
        m = np.stack([m[..., 0] ** 2 - m[..., 1] ** 2, 2 * m[..., 0] * m[..., 1]], axis=-1)
    x0, y0 = np.floor(q[..., 0]), np.floor(q[..., 1])
    fx, fy = q[..., 0] - x0, q[..., 1] - y0
    base = np.arange(len(poses))[:, None] * (hp * wp)
    n = lp.points.shape[0]
    corners = (
        (0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)),
        (0, 1, (1 - fx) * fy), (1, 1, fx * fy),
    )  # fmt: skip
    out = []
    for comp in range(2):
        acc = np.zeros(len(poses) * hp * wp)
        for dx, dy, w in corners:
            idx = base + ((y0 + dy) % hp).astype(np.int64) * wp + ((x0 + dx) % wp).astype(np.int64)
            acc += np.bincount(idx.ravel(), (w * m[..., comp]).ravel(), minlength=acc.size)
        k = acc.reshape(len(poses), hp, wp).astype(np.float32) / n
        out.append(np.conj(np.fft.rfft2(k)).astype(np.complex64))
    return np.stack(out)


def _kernels(model, lv: int, poses: np.ndarray, keys: np.ndarray, shape, doubled: bool):
    """The kernels of poses, from the model's cache: whole batches (a cold search's grid)
    and single lattice poses (a tracking window's few poses, which shift every frame)."""
    batch_key = (lv, shape, doubled, keys.tobytes())
    hit = model._cache.get(batch_key)
    if hit is not None:
        return hit
    per = model._cache.setdefault((lv, shape, doubled), {})
    missing = [i for i, k in enumerate(map(tuple, keys)) if k not in per]
    if missing:
        if len(per) + len(missing) > MAX_POSES:
            per.clear()
            missing = list(range(len(keys)))
        built = _build(model, lv, poses[missing], shape, doubled)
        for j, i in enumerate(missing):
            per[tuple(keys[i])] = built[:, j]
    res = np.stack([per[tuple(k)] for k in keys], axis=1)
    if len(keys) > 32:
        batches = [k for k in model._cache if len(k) == 4]
        if len(batches) >= MAX_CACHE:
            model._cache.pop(batches[0])
        model._cache[batch_key] = res
    return res


def _field(level: Level, doubled: bool, shape):
    """FFT of the spread unit-gradient field, zero-padded to shape, (2, Hp, Wp//2+1)."""
    gx, gy = level.gx, level.gy
    mag = np.hypot(gx, gy)
    ok = mag > level.min_contrast
    ux = np.where(ok, gx / np.maximum(mag, 1e-12), 0).astype(np.float32)
    uy = np.where(ok, gy / np.maximum(mag, 1e-12), 0).astype(np.float32)
    if doubled:
        ux, uy = ux * ux - uy * uy, 2 * ux * uy
    out = []
    for comp in (ux, uy):
        f = cv2.GaussianBlur(comp, (0, 0), SPREAD_SIGMA_PX)
        pad = np.zeros(shape, np.float32)
        pad[: f.shape[0], : f.shape[1]] = f
        out.append(np.fft.rfft2(pad))
    return out


def coarse_candidates(model, level: Level, lv, arange, srange, polarity, roi, *, keep, floor):
    """Best poses [x, y, angle_rad, sx, sy] on level lv (level px), at most `keep`, each
    scoring at least `floor` (coarse score) and apart by half the template's radius."""
    poses, keys = pose_grid(model, lv, arange, srange)
    h, w = level.gx.shape
    r = int(np.ceil(model.levels[lv].r_max * srange[:, 1].max())) + 2
    shape = (cv2.getOptimalDFTSize(h + 2 * r), cv2.getOptimalDFTSize(w + 2 * r))
    doubled = polarity == "any"
    kern = _kernels(model, lv, poses, keys, shape, doubled)
    fx, fy = _field(level, doubled, shape)
    maps = np.fft.irfft2(kern[0] * fx + kern[1] * fy, s=shape)[:, :h, :w]
    if polarity == "global":
        maps = np.abs(maps)
    best = maps.max(axis=0)
    arg = maps.argmax(axis=0)
    k = level.scale
    x0, y0 = int(np.floor(roi[0] / k)), int(np.floor(roi[1] / k))
    x1, y1 = int(np.ceil((roi[0] + roi[2]) / k)), int(np.ceil((roi[1] + roi[3]) / k))
    allowed = np.zeros_like(best, bool)
    allowed[max(y0, 0) : max(y1, 0) + 1, max(x0, 0) : max(x1, 0) + 1] = True
    peaks = (best >= cv2.dilate(best, np.ones((3, 3), np.uint8))) & allowed & (best >= floor)
    ys, xs = np.nonzero(peaks)
    order = np.argsort(-best[ys, xs])
    out: list[np.ndarray] = []
    scores: list[float] = []
    min_dist = 0.5 * model.levels[lv].r_max
    for i in order:
        p = np.array([xs[i], ys[i]], float)
        if all(np.hypot(*(p - o[:2])) >= min_dist for o in out):
            out.append(np.concatenate([p, poses[arg[ys[i], xs[i]], 2:]]))
            scores.append(float(best[ys[i], xs[i]]))
        if len(out) >= keep:
            break
    return out, scores
