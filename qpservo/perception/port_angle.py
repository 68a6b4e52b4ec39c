"""The port's angle refined on the grey image: the taught view aligned to the frame.

The template's angle comes from the mask (hard or soft): the port's hinge is a few
pixels at 320x240, and a mask's 0.5 level under saturating light, glare, blur or
noise is not where the hinge's edges are, so the matched angle is off by up to ~2 deg
where the success bound is 0.5 deg. The grey image holds the edges at sub-pixel
precision: this module aligns the taught view's grey patch (the taught region O and a
band around it: the ring's and the hinge's edges) to the frame by a similarity
``q = c1 + t + s R(theta) (p - c0)`` with a photometric gain, bias and a linear ramp
of the bias across the patch (flicker, exposure, a light falling off across the port:
glare's bias at the goal -0.24 -> -0.16 deg on seed 3, -0.20 -> 0.00 deg on seed 1), by
Gauss-Newton with Huber weights (a hose over part of the ring is
down-weighted), started at the match's pose. The rotation ``theta`` of the fitted
similarity is the frame's angle against the taught one, independent of where its
centre is taken (a centre error of 0.1 px at the hinge's 33 px radius would otherwise
read as 0.17 deg). Only the angle is used (:func:`aligned`): region O becomes the taught
region turned by ``theta``, scaled and moved onto the match's region (its centroid and
area, i.e. the lateral and depth features, stay the match's). The match's own region
is not turned instead: its alpha is not its angle (the hinge makes the ring's region
only slightly anisotropic, so the match's 0.3 % difference of its two axis scales
turned alpha by 0.4 deg on a bright render).

Each read carries its standard error (from the Gauss-Newton normal matrix and the
residual's spread) and the normalised correlation of the aligned patches: a read whose
angle is not resolved (hinge hidden, image too blurred) says so (``ok`` False) and the
chain keeps the match's angle; at convergence the episode stops on it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from qpservo.perception.shape_match import Match, Region
from qpservo.perception.shape_match.pyramid import to_grey

#: the band around the taught region whose pixels are aligned [px]
BAND_PX = 3
#: both images are smoothed by a Gaussian of this sigma [px] (basin, noise)
SMOOTH_SIGMA_PX = 1.0
#: a read is resolved when its angle's standard error is below this [deg] ...
MAX_SIGMA_DEG = 0.25
#: ... the aligned patches correlate at least this much ...
MIN_NCC = 0.8
#: ... the key's pixels (those carrying the rotation) are this much inliers (a hose
#: over part of the hinge: 0.6 with the read right within 0.05 deg; the key painted
#: over: 0.001) ...
MIN_KEY_WEIGHT = 0.3
#: the key: the taught pixels whose rotational derivative is at least this share of the
#: largest (the hinge's sides; a round ring's edges carry none)
KEY_SHARE = 0.25
#: ... and it stays within this of the match's angle [deg]: a sanity bound, the hinge
#: spans ~ +-11 deg about the port's centre. A wrong basin shows in the standard error and
#: the key's weight (a read 29 deg off: 0.48 deg, 0.42); a match locked ~20 deg off while
#: the read was right (bright seed 8: 10.2 deg read, 10.2 deg true) must not reject it
MAX_STEP_DEG = 25.0
HUBER_K = 1.5  # Huber's constant, in units of the residuals' robust spread
#: the robust spread's floor [grey levels]: where most pixels match exactly (flat paint,
#: the ring), the spread is tiny and the hinge's misaligned edges, the very pixels that
#: tell the angle, would be weighed as outliers (measured on a synthetic 0.3 deg turn:
#: read as 0.0001 deg without the floor); a hose over the ring differs by ~100
HUBER_FLOOR = 8.0
MAX_ITER = 15


@dataclass(frozen=True)
class AngleRead:
    """The grey image's angle of a frame against the taught view.

    ``theta_deg``: the rotation taught -> frame [deg] (x right, y down, as the matcher);
    ``sigma_deg``: its standard error; ``ncc``: the aligned patches' correlation;
    ``ok``: resolved (``sigma_deg``, ``ncc`` and the step within the module's bounds);
    ``reason``: why not, in words (empty when ok); ``iterations``: Gauss-Newton steps;
    ``key_weight``: the share of the key's rotation information (the pixels along the
    hinge's sides) the robust fit keeps as inliers (low: the key hidden or changed)."""

    theta_deg: float
    sigma_deg: float
    ncc: float
    ok: bool
    reason: str = ""
    iterations: int = 0
    key_weight: float = 1.0  # the share of the key's rotation information that agrees


def grey(rgb: np.ndarray) -> np.ndarray:
    """(H, W) float32 luminance of an (H, W, 3) uint8 image, smoothed (module constants)."""
    return cv2.GaussianBlur(to_grey(np.ascontiguousarray(rgb)), (0, 0), SMOOTH_SIGMA_PX)


def _similarity(m: Match) -> tuple[np.ndarray, float, float]:
    """(centre (2,) [px], angle [rad], scale) of a match's pose (its axes' mean scale)."""
    return np.array([m.x, m.y]), np.radians(m.axis_angle_deg), float(np.sqrt(m.scale_x * m.scale_y))


def _rot(a: float) -> np.ndarray:
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


class GreyAngle:
    """Aligns the taught view's grey patch to a frame (module docstring)."""

    def __init__(self, rgb: np.ndarray, taught: Match, region: np.ndarray) -> None:
        """``rgb`` (H, W, 3) the taught view; ``taught`` its match; ``region`` (H, W)
        bool its region O."""
        g = grey(rgb)
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * BAND_PX + 1, 2 * BAND_PX + 1))
        band = cv2.dilate(np.asarray(region, np.uint8), k).astype(bool)
        v, u = np.nonzero(band)
        if u.size < 50:
            raise ValueError(f"GreyAngle: the taught region has {u.size} pixels (need >= 50)")
        self.taught = taught
        self.c0, self.a0, self.s0 = _similarity(taught)
        self.a0_deg = float(np.degrees(self.a0))  # the taught match's axis angle [deg]
        self.p = np.stack([u, v], axis=1).astype(np.float64) - self.c0  # (N, 2) about c0
        self.T = g[v, u].astype(np.float64)  # (N,)
        self.r_patch = float(np.abs(self.p).max())
        gx = cv2.Scharr(g, cv2.CV_32F, 1, 0)[v, u] / 32.0
        gy = cv2.Scharr(g, cv2.CV_32F, 0, 1)[v, u] / 32.0
        d_theta = np.abs(gy * self.p[:, 0] - gx * self.p[:, 1])  # |dT/dtheta| [grey/rad]
        self.key = d_theta >= KEY_SHARE * d_theta.max()  # (N,) bool
        self.key_info = d_theta**2 * self.key

    def read(self, rgb: np.ndarray, m: Match) -> AngleRead:
        """The frame's rotation against the taught view, started at the pose of ``m``
        (the frame's match, or that match turned to a better first guess)."""
        g = grey(rgb)
        gx = cv2.Scharr(g, cv2.CV_32F, 1, 0) / 32.0
        gy = cv2.Scharr(g, cv2.CV_32F, 0, 1) / 32.0
        c1, a1, s1 = _similarity(m)
        th0 = a1 - self.a0
        # theta, ln s, t (2), gain, bias, and the bias's ramp across the patch (2)
        x = np.array([th0, np.log(s1 / self.s0), 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
        it, w, r, J = 0, None, None, None
        for it in range(1, MAX_ITER + 1):
            r, J, inside = self._residual(x, c1, g, gx, gy)
            if inside.mean() < 0.9:
                return AngleRead(
                    np.degrees(x[0]), np.inf, 0.0, False, "the patch leaves the image", it
                )
            w = _huber_weights(r) * inside
            JW = J * w[:, None]
            try:
                dx = np.linalg.solve(JW.T @ J + 1e-9 * np.eye(x.size), -(JW.T @ r))
            except np.linalg.LinAlgError:
                return AngleRead(np.degrees(x[0]), np.inf, 0.0, False, "singular alignment", it)
            x = x + dx
            if abs(dx[0]) < 2e-5 and np.abs(dx[2:4]).max() < 5e-3:  # 0.001 deg, 0.005 px
                break
        r, J, inside = self._residual(x, c1, g, gx, gy)
        w = _huber_weights(r) * inside
        return self._verdict(x, th0, r, J, w, it)

    def _residual(self, x, c1, g, gx, gy):
        """Residuals (N,), Jacobian (N, 8) and in-image flags (N,) at parameters ``x`` (8,)."""
        th, ls, tx, ty, gain, bias, bx, by = x
        s = np.exp(ls)
        R = _rot(th)
        sp = s * (self.p @ R.T)  # (N, 2) s R p
        q = c1 + np.array([tx, ty]) + sp
        qx, qy = q[:, 0].astype(np.float32), q[:, 1].astype(np.float32)
        H, W = g.shape
        inside = ((qx >= 1) & (qx <= W - 2) & (qy >= 1) & (qy <= H - 2)).astype(float)

        def at(img):
            out = cv2.remap(
                img, qx[None], qy[None], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
            )
            return out[0].astype(np.float64)

        I, Ix, Iy = at(g), at(gx), at(gy)
        pn = self.p / self.r_patch  # (N, 2) in [-1, 1]: the ramp's coordinates
        r = gain * I + bias + pn @ np.array([bx, by]) - self.T
        dth = np.stack([-sp[:, 1], sp[:, 0]], axis=1)  # d(sRp)/dtheta
        J = np.empty((r.size, 8))
        J[:, 0] = gain * (Ix * dth[:, 0] + Iy * dth[:, 1])
        J[:, 1] = gain * (Ix * sp[:, 0] + Iy * sp[:, 1])
        J[:, 2] = gain * Ix
        J[:, 3] = gain * Iy
        J[:, 4] = I
        J[:, 5] = 1.0
        J[:, 6:8] = pn
        return r, J, inside

    def _verdict(self, x, th0, r, J, w, it) -> AngleRead:
        """The read with its standard error, correlation and verdict."""
        n = max(float(w.sum()) - J.shape[1], 1.0)
        var = float((w * r**2).sum()) / n
        try:
            cov = var * np.linalg.inv((J * w[:, None]).T @ J)
            sigma = float(np.degrees(np.sqrt(max(cov[0, 0], 0.0))))
        except np.linalg.LinAlgError:
            sigma = np.inf
        fit = self.T + r  # the aligned frame in the taught view's photometry
        ncc = _weighted_ncc(fit, self.T, w)
        key_w = float((w * self.key_info).sum() / max(self.key_info.sum(), 1e-12))
        theta = float(np.degrees(x[0]))
        step = abs(theta - np.degrees(th0))
        why = []
        if not np.isfinite(sigma) or sigma > MAX_SIGMA_DEG:
            why.append(f"the angle's standard error {sigma:.2f} deg > {MAX_SIGMA_DEG} deg")
        if ncc < MIN_NCC:
            why.append(f"the aligned views correlate at {ncc:.2f} < {MIN_NCC}")
        if key_w < MIN_KEY_WEIGHT:
            why.append(f"the key's pixels agree at {key_w:.2f} < {MIN_KEY_WEIGHT} (key hidden?)")
        if step > MAX_STEP_DEG:
            why.append(f"{step:.1f} deg from the match's angle (> {MAX_STEP_DEG})")
        return AngleRead(theta, sigma, ncc, not why, "; ".join(why), it, key_w)


def _huber_weights(r: np.ndarray) -> np.ndarray:
    """Huber IRLS weights of residuals ``r`` (N,), scale from their median absolute value."""
    scale = max(1.4826 * float(np.median(np.abs(r - np.median(r)))), HUBER_FLOOR)
    a = np.abs(r) / (HUBER_K * scale)
    return np.where(a <= 1.0, 1.0, 1.0 / np.maximum(a, 1e-12))


def _weighted_ncc(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> float:
    sw = float(w.sum())
    if sw <= 0:
        return 0.0
    am, bm = (w * a).sum() / sw, (w * b).sum() / sw
    da, db = a - am, b - bm
    den = np.sqrt((w * da**2).sum() * (w * db**2).sum())
    return float((w * da * db).sum() / den) if den > 0 else 0.0


def aligned(taught: Match, seen: Match, theta_deg: float) -> Match:
    """``seen`` with its contours and region replaced by the taught match's, turned by
    ``theta_deg`` [deg] (x right, y down) and scaled and moved so that the region's
    centroid and area are ``seen``'s: the region's orientation is the taught one's plus
    ``theta_deg`` exactly, its centroid and area (lateral, depth) the match's."""
    c_t, c_s = taught.region.centroid, seen.region.centroid
    k = float(np.sqrt(seen.region.area / taught.region.area))
    A = k * _rot(np.radians(theta_deg))

    def move(p: np.ndarray) -> np.ndarray:
        return (np.asarray(p, float) - c_t) @ A.T + c_s

    region = Region(
        tuple(move(p) for p in taught.region.outer), tuple(move(p) for p in taught.region.holes)
    )
    angle = None if taught.angle_deg is None else taught.angle_deg + theta_deg
    return replace(
        seen,
        angle_deg=angle,
        axis_angle_deg=taught.axis_angle_deg + theta_deg,
        contour=tuple(move(p) for p in taught.contour),
        region=region,
    )
